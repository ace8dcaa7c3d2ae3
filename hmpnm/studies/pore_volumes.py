"""Pore volumes that follow the grains (``[run] pore_volumes``): their volume balance
and their effect on the paper's deformed cases, for ``hmpnm validate``
(docs/pore_volumes.md)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from ..backends import get as get_backend
from ..case import paper
from ..jobs.run import run
from .checks import Row, verdict
from .on_pack import SQUARE, OnPack

#: The cases the effect is measured on (issue 15): S17 deforms, S16 deforms most.
CASES = ("S17", "S16")

#: Moving volumes become the default if they move a result by more than this (issue 15).
DEFAULT_THRESHOLD = 0.01


def _change(new: float, old: float) -> float:
    """Relative change new/old − 1 (0 where both are 0, e.g. grains held)."""
    if old == 0.0:
        return 0.0 if new == 0.0 else float("inf")
    return new / old - 1.0


def mass_balance_row(n: int = 20, on: OnPack = SQUARE) -> Row:
    """Q·t against the invaded volume at breakthrough of a coupled run (S17, every
    event; spring on the lattice, contact on other packs) whose pore volumes follow
    the grains: a validation row."""
    case = on.case(paper("S17").replace(**{"network.n": n}))
    backend = "spring" if on.is_square else "contact"
    res = run(case, backend=backend, coupling_every=1, pore_volumes="moving")
    f, net = res.fields, res.network
    invaded = float(np.sum(f["pore_saturation"] * f["pore_volume_m3"]))
    invaded -= float(net.pore_volume[net.inlet])
    injected = float(res.summary["injected_volume_m3"])
    err = abs(invaded / injected - 1)
    change = res.summary["max_pore_volume_change"]
    return Row(
        check=f"mass balance with pore volumes that follow the grains (S17, n = {n}, "
        f"{backend}){on.label}",
        measured=f"invaded − inlet = {invaded:.9e} m³ vs Q·t = {injected:.9e} m³ ({err:.1e})",
        reference="equal (incompressible fluids; pore dilation in storage)",
        source="conservation of volume",
        tolerance="1e-9 relative",
        status=verdict(err <= 1e-9),
        note=f"pore volumes changed by up to {change:.0%}",
    )


def effect(
    n: int = 50,
    backends: Sequence[str] = ("spring",),
    cases: Sequence[str] = CASES,
    on: OnPack = SQUARE,
) -> pd.DataFrame:
    """Each case on each backend (every-event coupling) with fixed and with moving
    pore volumes: breakthrough saturation, max |u|, P_max and their relative change
    (a backend not installed, or not running on the pack ``on``, is left out)."""
    rows: list[dict[str, Any]] = []
    for backend in backends:
        cls = get_backend(backend)
        if not cls.available() or cls.refuses_pack(on.kind):
            continue
        for cid in cases:
            case = on.case(paper(cid).replace(**{"network.n": n}))
            got = {}
            for mode in ("fixed", "moving"):
                t0 = time.perf_counter()
                s = run(case, backend=backend, coupling_every=1, pore_volumes=mode).summary
                got[mode] = (s, time.perf_counter() - t0)
            (sf, wf), (sm, wm) = got["fixed"], got["moving"]
            row: dict[str, Any] = {"case": cid, "backend": backend, "n": n}
            for key, name in (
                ("saturation_at_breakthrough", "S_bt"),
                ("max_displacement_m", "max_u_m"),
                ("P_max_Pa", "P_max_Pa"),
                ("events", "events"),
            ):
                row[f"{name}_fixed"] = sf[key]
                row[f"{name}_moving"] = sm[key]
                if name != "events":
                    row[f"{name}_change"] = _change(sm[key], sf[key])
            row["max_pore_volume_change"] = sm["max_pore_volume_change"]
            row["valid_fixed"], row["valid_moving"] = sf["valid"], sm["valid"]
            row["wall_s_fixed"], row["wall_s_moving"] = wf, wm
            rows.append(row)
    return pd.DataFrame(rows)


def section(table: pd.DataFrame, threshold: float = DEFAULT_THRESHOLD, on: OnPack = SQUARE) -> str:
    """The report's markdown section on ``table`` (from :func:`effect` on ``on``)."""
    if not len(table):
        return (
            "## Pore volumes that follow the grains\n\nNot measured"
            f"{on.label}: none of the backends asked for is installed here and runs on "
            "that pack (spring runs on the square lattice only).\n"
        )
    lines = [
        "## Pore volumes that follow the grains",
        "",
        'Each case with `[run] pore_volumes = "fixed"` (the initial (8 − 4π/3) a³) and '
        '`"moving"` (each cell from its four grains, less the grain wedges; '
        "docs/pore_volumes.md), every-event coupling. Moving volumes become the "
        f"default if they move a result by more than {threshold:.0%}.",
        "",
        "| case | backend | n | S_bt fixed | S_bt moving | change | max \\|u\\| fixed (mm) "
        "| max \\|u\\| moving (mm) | change | P_max change | largest pore dilation | valid |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in table.itertuples():
        valid = "yes" if r.valid_fixed and r.valid_moving else "no (outside the model's limits)"
        lines.append(
            f"| {r.case} | {r.backend} | {r.n} | {r.S_bt_fixed:.4f} | {r.S_bt_moving:.4f} "
            f"| {r.S_bt_change:+.2%} | {1e3 * r.max_u_m_fixed:.4f} | {1e3 * r.max_u_m_moving:.4f} "
            f"| {r.max_u_m_change:+.2%} | {r.P_max_Pa_change:+.2%} "
            f"| {r.max_pore_volume_change:.0%} | {valid} |"
        )
    if len(table):
        worst = float(
            np.max(np.abs(table[["S_bt_change", "max_u_m_change"]].to_numpy(dtype=float)))
        )
        verdict = "above" if worst > threshold else "within"
        lines += [
            "",
            f"Largest change of S_bt or max |u| here: {worst:.2%}, {verdict} the "
            f"{threshold:.0%} that makes moving volumes the default. Moving volumes are "
            "the default: over the 50 paper cases at n = 50 (benchmarks/"
            "pore_volumes_sweep.py, docs/data/pore_volumes_sweep.csv) they move a valid "
            "result by more than that (docs/pore_volumes.md).",
        ]
    return "\n".join([*lines, ""])
