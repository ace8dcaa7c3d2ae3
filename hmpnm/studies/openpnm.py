"""OpenPNM as an outside reference (hmpnm validate, tests, benchmarks): its invasion
percolation on hmpnm's network (same indices).

Needs OpenPNM (the ``bench`` extra); pass the imported module as ``op``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..network import Network


def openpnm_network(op: Any, net: Network) -> Any:
    """An OpenPNM network with our pores and throats (same indices)."""
    coords = np.column_stack([net.pore_coords, np.zeros(net.n_pores)])
    # (each throat's pores in ascending order, as OpenPNM keeps them: the same throats)
    return op.network.Network(coords=coords, conns=np.sort(net.throat_conns, axis=1))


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
