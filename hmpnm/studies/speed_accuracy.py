"""Speed against accuracy: every method combination on contrasting cases.

For each case and family, every method (flow mode × backend × coupling) is run
once, timed, and compared with the family's reference: every-event spring for
the spring family (n = 50), the finest-interval DEM run for the DEM family
(n = 20).  Errors: max |u| (relative), displacement-field RMSD (relative to
the reference's max |u|), breakthrough saturation (absolute), P_max
(relative), and the invaded set (1 − Jaccard index).  ``error`` is the worst
of these, with the two displacement errors taken relative to the larger of
the reference's max |u| and the deformation threshold (10 % of a grain
diameter): on a case that does not deform, a method that misses a
displacement far below the threshold still answers the question.  The chart
plots log wall time against log error with the Pareto front of each panel.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..backends import get as get_backend
from ..case import paper
from ..io import figures
from ..io.figures import ERROR_FLOOR
from ..io.outdir import check_target, replacing
from ..jobs.run import run
from ..physics import dimensionless as dl
from ..physics import displacement_rmsd

#: Contrasting paper cases: (id, regime label) — by their pressure ratios.
CASES = (
    ("S30", "capillary-dominated"),
    ("S3", "drag-dominated"),
    ("S16", "mixed"),
    ("S1", "none"),
)


@dataclass(frozen=True)
class Method:
    """One way to run a case."""

    label: str
    backend: str
    flow_mode: str = "dynamic"
    coupling_every: int = 1
    pressure_tol_pc: float | None = None
    """Coupling pressure tolerance as a multiple of the capillary pressure 4γ/a."""
    conductance_tol: float = 0.0
    fidelity: str = "fixed"
    family: str = "spring"

    def run_kwargs(self, case) -> dict[str, Any]:
        kw: dict[str, Any] = {
            "backend": self.backend,
            "flow_mode": self.flow_mode,
            "coupling_every": self.coupling_every,
            "conductance_tol": self.conductance_tol,
            "refine_coupling": False,
            "fidelity": self.fidelity,
        }
        if self.pressure_tol_pc is not None:
            pc = dl.capillary_pressure(
                case.fluids.interfacial_tension_N_per_m, case.grains.radius_m
            )
            kw["coupling_pressure_tol_Pa"] = self.pressure_tol_pc * pc
        return kw


def spring_methods() -> list[Method]:
    m = [Method("spring, every event (reference)", "spring")]
    m += [Method(f"spring, every {k}", "spring", coupling_every=k) for k in (5, 20, 100)]
    m += [Method(f"spring, Δp > {f:g}·Pc", "spring", pressure_tol_pc=f) for f in (1.0, 3.0, 10.0)]
    m += [
        Method("spring, every event, conductance tol 1e-2", "spring", conductance_tol=1e-2),
        Method("rigid, dynamic", "rigid"),
        Method("spring, quasi-static IP", "spring", flow_mode="quasi-static"),
        Method("rigid, quasi-static IP", "rigid", flow_mode="quasi-static"),
        Method("auto", "spring", fidelity="auto"),
    ]
    return m


def dem_methods() -> list[Method]:
    m = [Method("yade, every 5 (reference)", "yade", coupling_every=5, family="dem")]
    m += [Method(f"yade, every {k}", "yade", coupling_every=k, family="dem") for k in (25, 100)]
    m += [
        Method(f"liggghts, every {k}", "liggghts", coupling_every=k, family="dem")
        for k in (5, 25, 100)
    ]
    m += [
        Method("spring, every event", "spring", family="dem"),
        Method("rigid, dynamic", "rigid", family="dem"),
    ]
    return m


def _metrics(res, ref) -> dict[str, float]:
    s, r = res.summary, ref.summary
    u, ur = res.fields["grain_displacement_m"], ref.fields["grain_displacement_m"]
    umax_ref = max(r["max_displacement_m"], 1e-30)
    scale = max(r["max_displacement_m"], r["deformation_threshold_m"])
    inv = res.fields["pore_status"] == 2
    inv_r = ref.fields["pore_status"] == 2
    jac = np.count_nonzero(inv & inv_r) / max(np.count_nonzero(inv | inv_r), 1)
    e = {
        "err_max_u": abs(s["max_displacement_m"] - r["max_displacement_m"]) / umax_ref,
        "err_rmsd": displacement_rmsd(u, ur) / umax_ref,
        "err_saturation": abs(s["saturation_at_breakthrough"] - r["saturation_at_breakthrough"]),
        "err_p_max": abs(s["P_max_Pa"] - r["P_max_Pa"]) / max(r["P_max_Pa"], 1e-30),
        "err_invasion": 1.0 - jac,
    }
    d_u = abs(s["max_displacement_m"] - r["max_displacement_m"]) / scale
    d_rmsd = e["err_rmsd"] * umax_ref / scale
    e["error"] = max(d_u, d_rmsd, e["err_saturation"], e["err_p_max"], e["err_invasion"])
    return e


def pareto(points: np.ndarray) -> np.ndarray:
    """Mask of the points (wall, error) no other point beats in both (ties kept)."""
    keep = np.ones(len(points), dtype=bool)
    for i, (t, e) in enumerate(points):
        better = (
            (points[:, 0] <= t) & (points[:, 1] <= e) & ((points[:, 0] < t) | (points[:, 1] < e))
        )
        keep[i] = not better.any()
    return keep


def study(
    out: str | Path,
    *,
    cases: tuple[tuple[str, str], ...] = CASES,
    n_spring: int = 50,
    n_dem: int = 20,
    spring: list[Method] | None = None,
    dem: list[Method] | None = None,
    progress: Callable[[str], None] | None = None,
    overwrite: bool = False,
) -> pd.DataFrame:
    """Run every method on every case; write speed_accuracy.csv and .png into ``out``
    (new, empty, or an earlier chart output replaced with ``overwrite``), together.
    A run outside the model's validity is kept in the table with ``valid`` False and
    its reasons, drawn apart and never on a Pareto front or chosen as best."""
    out = Path(out)
    check_target(out, "chart", overwrite=overwrite)
    families = [("spring", n_spring, spring if spring is not None else spring_methods())]
    dem_list = dem if dem is not None else dem_methods()
    dem_list = [m for m in dem_list if get_backend(m.backend).available()]
    if dem_list and dem_list[0].backend in ("yade", "liggghts"):
        families.append(("dem", n_dem, dem_list))
    rows = []
    for cid, regime in cases:
        for family, n, methods in families:
            case = paper(cid).replace(**{"network.n": n})
            ref = None
            for m in methods:
                if progress:
                    progress(f"{cid} n={n}: {m.label}")
                t0 = time.perf_counter()
                try:
                    res = run(case, **m.run_kwargs(case))
                    err = None
                except Exception as exc:
                    res, err = None, f"{type(exc).__name__}: {exc}"
                wall = time.perf_counter() - t0
                if ref is None:
                    if res is None:
                        raise RuntimeError(f"{cid}: the reference {m.label} failed: {err}")
                    ref = res
                row = {
                    "case": cid,
                    "regime": regime,
                    "family": family,
                    "n": n,
                    "method": m.label,
                    "backend": m.backend,
                    "flow_mode": m.flow_mode,
                    "wall_s": wall,
                    "failed": err or "",
                }
                if res is not None:
                    row.update(_metrics(res, ref))
                    s = res.summary
                    row.update(
                        max_displacement_m=s["max_displacement_m"],
                        saturation=s["saturation_at_breakthrough"],
                        P_max_Pa=s["P_max_Pa"],
                        coupling_steps=s["coupling_steps"],
                        deformed=s["deformed"],
                        rearranged=s["rearranged"],
                        valid=s["valid"],
                        validity_reasons="; ".join(s["validity_reasons"]),
                    )
                rows.append(row)
    table = pd.DataFrame(rows)
    if "valid" not in table:
        table["valid"] = False
    table["valid"] = table["valid"].fillna(False).astype(bool)
    table["pareto"] = False
    for _, grp in table[(table["failed"] == "") & table["valid"]].groupby(["case", "family"]):
        pts = np.column_stack([grp["wall_s"], np.maximum(grp["error"], ERROR_FLOOR)])
        table.loc[grp.index[pareto(pts)], "pareto"] = True
    with replacing(out, "chart") as tmp:
        table.to_csv(tmp / "speed_accuracy.csv", index=False)
        figures.save(figures.speed_accuracy_chart(table), tmp / "speed_accuracy.png")
    return table


def best_per_regime(table: pd.DataFrame, tolerance: float = 0.05) -> pd.DataFrame:
    """The fastest method within ``tolerance`` error of its reference, per case and family."""
    valid = table["valid"] if "valid" in table else True
    ok = table[(table["failed"] == "") & valid & (table["error"] <= tolerance)]
    idx = ok.groupby(["case", "family"])["wall_s"].idxmin()
    cols = ["case", "regime", "family", "method", "wall_s", "error", "err_max_u"]
    return ok.loc[idx, cols].reset_index(drop=True)
