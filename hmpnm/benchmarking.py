"""Helpers shared by benchmarks/ and the tests that compare with other codes."""

from __future__ import annotations

import csv
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .network import Network


def write_rows(rows: list[dict[str, Any]], path: Path) -> Path:
    """Write benchmark rows as CSV (columns: every key, in order of first use)."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return path


def best_of(fn: Callable[[], Any], repeat: int = 3, warmup: int = 1) -> tuple[float, Any]:
    """Best wall time (s) of ``repeat`` calls after ``warmup`` calls, and the last result."""
    result = None
    for _ in range(warmup):
        result = fn()
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def openpnm_network(op: Any, net: Network) -> Any:
    """An OpenPNM network with our pores and throats (same indices)."""
    coords = np.column_stack([net.pore_coords, np.zeros(net.n_pores)])
    return op.network.Network(coords=coords, conns=net.throat_conns.copy())


def openpnm_invasion(
    op: Any, net: Network, entry: np.ndarray, pn: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """OpenPNM's InvasionPercolation with trapping on our network and entry pressures.

    Returns (pore invasion sequence before trapping — OpenPNM's apply_trapping
    overwrites the outlets' entries in place —, trapped mask).
    """
    pn = openpnm_network(op, net) if pn is None else pn
    phase = op.phase.Phase(network=pn)
    phase["throat.entry_pressure"] = np.asarray(entry, dtype=float)
    ip = op.algorithms.InvasionPercolation(network=pn, phase=phase)
    ip.set_inlet_BC(pores=[net.inlet])
    ip.run()
    seq = np.array(ip["pore.invasion_sequence"], dtype=float)
    ip.set_outlet_BC(pores=np.flatnonzero(net.outlets))
    ip.apply_trapping()
    return seq, np.asarray(ip["pore.trapped"], dtype=bool)
