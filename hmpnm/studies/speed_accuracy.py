"""Speed against accuracy: every method against a converged DEM reference.

For each case, at each lattice size asked for (default n = 20; the rows carry
their ``n``), the reference is the highest-fidelity model converged
in its coupling interval: LIGGGHTS (YADE where LIGGGHTS is absent) coupled every
25 events, the interval halved (25, 12, 6, 3, 1) until max |u| moves by less
than ``REF_CONVERGENCE`` (2 %); the finer run of that last pair is the
reference.  The ladder relaxes each DEM solve to ``[dem] unbalanced_tol``
``REF_DEM_TOL`` (1e-5: converged in it on the small-load cases, where the
default 1e-3 is off by 1–2 %; docs/backends.md); the DEM engines measured as
methods run at the case's own tolerance (the default users run), and every row
says which (``dem_tol``, ``reference_dem_tol``).  A case whose max |u| still
moves at every-event coupling (S1 at n = 20) keeps the every-event run as reference,
flagged ``reference_converged`` False in the CSV and "NOT converged" in the
chart.

Every method (flow mode × backend × coupling, and ``auto``) is run once, timed
and compared with it: max |u| (relative), displacement-field RMSD (relative to
the reference's max |u|), breakthrough saturation (absolute), P_max (relative),
the invaded set (1 − Jaccard index), the deformed verdict.  ``error`` is the
worst of these, with the two displacement errors taken relative to the larger
of the reference's max |u| and the deformation threshold (10 % of a grain
diameter).  The model error of a backend is its every-event run's max |u|
error; ``err_max_u_coupling`` is a run's max |u| error against the same
backend and flow mode coupled at every event: the two side by side.  The rows
of auto's rungs (rigid, spring, contact at auto's coupling) make the measured
table :func:`model_errors` that ``--fidelity auto`` reads (data/model_errors.csv).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..backends import get as get_backend
from ..case import paper
from ..io import figures
from ..io.figures import ERROR_FLOOR
from ..io.outdir import holding, replacing
from ..jobs import fidelity as fid
from ..jobs.run import run
from ..physics import dimensionless as dl
from ..physics import displacement_rmsd

#: Contrasting paper cases: (id, regime label) — by their pressure ratios.
CASES = (
    ("S30", "capillary-dominated"),
    ("S3", "drag-dominated"),
    ("S16", "mixed"),
    ("S17", "mixed"),
    ("S1", "none"),
)
#: The reference's coupling intervals, coarsest first (each about half the last).
REF_INTERVALS = (25, 12, 6, 3, 1)
#: The reference is converged when halving its interval moves max |u| by less than this.
REF_CONVERGENCE = 0.02
#: The reference ladder's ``[dem] unbalanced_tol``: the loosest tolerance within 0.1 %
#: of every tighter one on the issue-13 cases, both engines (benchmarks/bench_contact.py
#: part dem_tolerance, REFERENCE_TOL in benchmarks/_contact_common.py).
REF_DEM_TOL = 1e-5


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
    rung: str = ""
    """The auto ladder's rung this method is the configuration of ("" if none)."""

    def run_kwargs(self, case) -> dict[str, Any]:
        kw: dict[str, Any] = {
            "flow_mode": self.flow_mode,
            "coupling_every": self.coupling_every,
            "conductance_tol": self.conductance_tol,
            "refine_coupling": False,
            "fidelity": self.fidelity,
        }
        if self.fidelity == "auto":  # auto picks all of it
            return {"fidelity": "auto"}
        kw["backend"] = self.backend
        if self.pressure_tol_pc is not None:
            pc = dl.capillary_pressure(
                case.fluids.interfacial_tension_N_per_m, case.grains.radius_m
            )
            kw["coupling_pressure_tol_Pa"] = self.pressure_tol_pc * pc
        return kw


def reference_engine() -> str | None:
    """LIGGGHTS if installed (≈7× faster per step than YADE, within 1 % on S17), else YADE."""
    return fid.dem_engine()


def methods(engine: str | None = "liggghts") -> list[Method]:
    """The methods compared with the reference (its own interval ladder apart)."""
    t = fid.DEFAULT
    ptol, ctol = t.pressure_tol_factor, t.conductance_tol
    m = [Method("rigid, dynamic", "rigid", rung="rigid")]
    m += [Method("rigid, quasi-static IP", "rigid", flow_mode="quasi-static")]
    for be in ("spring", "contact"):
        m += [
            Method(f"{be}, every event", be, rung=be),
            Method(f"{be}, every 25", be, coupling_every=25, rung=be),
            Method(
                f"{be}, Δp > {ptol:g}·Pc", be, pressure_tol_pc=ptol, conductance_tol=ctol, rung=be
            ),
            Method(f"{be}, quasi-static IP", be, flow_mode="quasi-static"),
        ]
    if engine is not None:
        m.append(Method(f"{engine}, every 100", engine, coupling_every=100))
    if engine != "yade" and get_backend("yade").available():
        m.append(Method("yade, every 25", "yade", coupling_every=25))
    m.append(Method("auto", "auto", fidelity="auto"))
    return m


def _metrics(res, ref) -> dict[str, Any]:
    s, r = res.summary, ref.summary
    u, ur = res.fields["grain_displacement_m"], ref.fields["grain_displacement_m"]
    umax_ref = max(r["max_displacement_m"], 1e-30)
    scale = max(r["max_displacement_m"], r["deformation_threshold_m"])
    inv = res.fields["pore_status"] == 2
    inv_r = ref.fields["pore_status"] == 2
    jac = np.count_nonzero(inv & inv_r) / max(np.count_nonzero(inv | inv_r), 1)
    e: dict[str, Any] = {
        "err_max_u": abs(s["max_displacement_m"] - r["max_displacement_m"]) / umax_ref,
        "err_rmsd": displacement_rmsd(u, ur) / umax_ref,
        "err_saturation": abs(s["saturation_at_breakthrough"] - r["saturation_at_breakthrough"]),
        "err_p_max": abs(s["P_max_Pa"] - r["P_max_Pa"]) / max(r["P_max_Pa"], 1e-30),
        "err_invasion": 1.0 - jac,
        "same_deformed": bool(s["deformed"]) == bool(r["deformed"]),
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


def _timed(case, m: Method):
    t0 = time.perf_counter()
    try:
        return run(case, **m.run_kwargs(case)), None, time.perf_counter() - t0
    except Exception as exc:
        return None, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0


def converged_reference(
    case,
    engine: str,
    intervals: tuple[int, ...] = REF_INTERVALS,
    tol: float = REF_CONVERGENCE,
    progress: Callable[[str], None] | None = None,
    dem_tol: float | None = REF_DEM_TOL,
) -> dict[str, Any]:
    """Run ``engine`` at each interval until max |u| moves by less than ``tol``,
    every run relaxed to ``[dem] unbalanced_tol`` ``dem_tol`` (None: the case's own).
    Where the first run fails at ``dem_tol`` (S16: the fractured pack flows, its
    relaxation stalls above 1e-5) the ladder runs at the case's own tolerance, and
    ``dem_tol_note`` says so.

    Returns {"result", "interval", "label", "wall_s", "converged", "change", "note",
    "runs", "dem_tol", "dem_tol_note", "dem_tol_requested", "case"}: the finer run
    of the last pair, its interval, label and wall time (s), whether the last
    halving moved max |u| by less than ``tol``, that relative change, why the ladder
    stopped short (a finer run failed), every ladder run as (Method, result,
    wall_s), the tolerance used, why it is not ``dem_tol`` ("" if it is), ``dem_tol``
    itself and the case as run."""
    own = case.dem.unbalanced_tol
    if dem_tol is None or dem_tol == own:
        return _ladder(case, engine, intervals, tol, progress)
    try:
        return _ladder(
            case.replace(**{"dem.unbalanced_tol": dem_tol}), engine, intervals, tol, progress
        )
    except _FirstRunFailed as exc:
        ref = _ladder(case, engine, intervals, tol, progress)
        ref["dem_tol_requested"] = dem_tol
        ref["dem_tol_note"] = (
            f"{exc.label} failed at unbalanced_tol {dem_tol:g} ({exc.err}); "
            f"the ladder ran at the case's {own:g}"
        )
        return ref


class _FirstRunFailed(RuntimeError):
    """The reference ladder's first (coarsest) run failed."""

    def __init__(self, case_id: str, label: str, err: str) -> None:
        super().__init__(f"{case_id}: the reference run {label} failed: {err}")
        self.label, self.err = label, err


def _ladder(case, engine, intervals, tol, progress) -> dict[str, Any]:
    """converged_reference's interval ladder at the case's own DEM settings."""
    runs: list[tuple[Method, Any, float]] = []
    change = float("nan")
    note = ""
    for k in intervals:
        m = Method(
            f"{engine}, every {k}" if k > 1 else f"{engine}, every event", engine, coupling_every=k
        )
        if progress:
            progress(f"{case.case_id} n={case.network.n}: reference ladder {m.label}")
        res, err, wall = _timed(case, m)
        if res is None:
            if not runs:
                raise _FirstRunFailed(case.case_id, m.label, err or "")
            note = f"{m.label} failed ({err}); the reference is the finest run that finished"
            break
        if runs:
            u0 = runs[-1][1].summary["max_displacement_m"]
            u1 = res.summary["max_displacement_m"]
            # Runs outside validity (grains held at a limit) can agree by
            # construction: only a pair of valid runs is judged (nan otherwise).
            valid = runs[-1][1].summary["valid"] and res.summary["valid"]
            change = abs(u1 - u0) / max(u1, 1e-30) if valid else float("nan")
        runs.append((m, res, wall))
        if change < tol:
            break
    m, res, wall = runs[-1]
    return {
        "result": res,
        "interval": m.coupling_every,
        "label": m.label,
        "wall_s": wall,
        "converged": bool(change < tol),
        "change": change,
        "note": note,
        "runs": runs,
        "dem_tol": case.dem.unbalanced_tol,
        "dem_tol_note": "",
        "dem_tol_requested": case.dem.unbalanced_tol,
        "case": case,
    }


def _row(cid, regime, case, m: Method, res, err, wall, ref) -> dict[str, Any]:
    row: dict[str, Any] = {
        "case": cid,
        "regime": regime,
        "load_regime": fid.load_regime(case),
        "n": case.network.n,
        "method": m.label,
        "backend": m.backend,
        "flow_mode": m.flow_mode,
        "coupling_every": m.coupling_every,
        "pressure_tol_pc": m.pressure_tol_pc,
        "conductance_tol": m.conductance_tol,
        "rung": m.rung,
        "dem_tol": case.dem.unbalanced_tol if m.backend in fid.DEM_ENGINES else np.nan,
        "wall_s": wall,
        "failed": err or "",
        "reference": ref["label"],
        "reference_interval": ref["interval"],
        "reference_converged": ref["converged"],
        "reference_change": ref["change"],
        "reference_dem_tol": ref["dem_tol"],
        "reference_dem_tol_note": ref["dem_tol_note"],
        "reference_dem_tol_requested": ref["dem_tol_requested"],
        "reference_wall_s": ref["wall_s"],
        "reference_note": ref["note"],
        "is_reference": res is ref["result"],
    }
    if res is not None:
        row.update(_metrics(res, ref["result"]))
        s = res.summary
        row.update(
            backend=s.get("backend", m.backend) if m.fidelity == "auto" else m.backend,
            max_displacement_m=s["max_displacement_m"],
            saturation=s["saturation_at_breakthrough"],
            P_max_Pa=s["P_max_Pa"],
            coupling_steps=s["coupling_steps"],
            deformed=s["deformed"],
            fractured=s["fractured"],
            rearranged=s["rearranged"],
            unstable=bool(s.get("unstable", False)),
            mechanics_stopped_at_event=s.get("mechanics_stopped_at_event"),
            valid=s["valid"],
            validity_reasons="; ".join(s["validity_reasons"]),
        )
        if m.fidelity == "auto":
            f = s["fidelity"]
            row.update(backend=f["backend"], auto_rung=f["rung"], auto_reason=f["reason"])
            if f["backend"] in fid.DEM_ENGINES:  # auto climbed to DEM: the case's tolerance
                row["dem_tol"] = case.dem.unbalanced_tol
            row["auto_escalated"] = f.get("escalated", "")
    return row


def _coupling_errors(table: pd.DataFrame) -> pd.Series:
    """max |u| error of each row against the same backend and flow mode at every
    event (the reference engine's rows: against the reference, its finest run)."""
    out = pd.Series(np.nan, index=table.index)
    if "err_max_u" in table:
        engine = table["reference"].str.split(",").str[0]
        same = (table["backend"] == engine) & (table["method"] != "auto")
        out[same] = table.loc[same, "err_max_u"]
    fine = table[(table["coupling_every"] == 1) & ~table["method"].str.contains("Δp|auto")]
    for (n, cid, be, fm), grp in table.groupby(["n", "case", "backend", "flow_mode"]):
        f = fine[
            (fine["n"] == n)
            & (fine["case"] == cid)
            & (fine["backend"] == be)
            & (fine["flow_mode"] == fm)
        ]
        if f.empty or "max_displacement_m" not in table:
            continue
        u_f = float(f["max_displacement_m"].iloc[0])
        out[grp.index] = (grp["max_displacement_m"] - u_f).abs() / max(u_f, 1e-30)
    return out


def study(
    out: str | Path,
    *,
    cases: tuple[tuple[str, str], ...] = CASES,
    n: int | Sequence[int] = 20,
    method_list: list[Method] | None = None,
    progress: Callable[[str], None] | None = None,
    overwrite: bool = False,
    reference_dem_tol: float = REF_DEM_TOL,
) -> pd.DataFrame:
    """Run the reference ladder (its DEM solves relaxed to ``[dem] unbalanced_tol``
    ``reference_dem_tol``) and every method (at the case's own tolerance) on every case
    at every lattice size ``n`` (one or several, each row carrying its own); write
    speed_accuracy.csv, model_errors.csv and speed_accuracy.png into ``out`` (new,
    empty, or an earlier chart output replaced with ``overwrite``), together.  A run
    outside the model's validity is kept with ``valid`` False and its reasons, drawn
    apart and never on a Pareto front or chosen as best."""
    out = Path(out)
    with holding(out, "chart", overwrite=overwrite):
        engine = reference_engine()
        if engine is None:
            raise RuntimeError("the speed–accuracy chart needs a DEM engine (LIGGGHTS or YADE)")
        mlist = method_list if method_list is not None else methods(engine)
        mlist = [m for m in mlist if m.fidelity == "auto" or get_backend(m.backend).available()]
        rows = []
        for size in [n] if isinstance(n, int) else list(dict.fromkeys(n)):
            for cid, regime in cases:
                case = paper(cid).replace(**{"network.n": size})
                ref = converged_reference(
                    case, engine, progress=progress, dem_tol=reference_dem_tol
                )
                for m, res, wall in ref["runs"]:
                    rows.append(_row(cid, regime, ref["case"], m, res, None, wall, ref))
                for m in mlist:
                    if progress:
                        progress(f"{cid} n={size}: {m.label}")
                    res, err, wall = _timed(case, m)
                    rows.append(_row(cid, regime, case, m, res, err, wall, ref))
        table = pd.DataFrame(rows)
        if "valid" not in table:
            table["valid"] = False
        table["valid"] = table["valid"].fillna(False).astype(bool)
        table["err_max_u_coupling"] = _coupling_errors(table)
        table["pareto"] = False
        for _, grp in table[(table["failed"] == "") & table["valid"]].groupby(["n", "case"]):
            pts = np.column_stack([grp["wall_s"], np.maximum(grp["error"], ERROR_FLOOR)])
            table.loc[grp.index[pareto(pts)], "pareto"] = True
        with replacing(out, "chart", overwrite=overwrite) as tmp:
            table.to_csv(tmp / "speed_accuracy.csv", index=False)
            model_errors(table).to_csv(tmp / "model_errors.csv", index=False)
            figures.save(figures.speed_accuracy_chart(table), tmp / "speed_accuracy.png")
        return table


def model_errors(table: pd.DataFrame) -> pd.DataFrame:
    """The rows auto's rule reads (data/model_errors.csv): per lattice size ``n``,
    case and rung configuration, max |u| error and verdict against the reference, the
    backend's own model error (its every-event run's max |u| error), and whether
    the run flagged itself (unstable, failed to converge, or its mechanics
    stopped past the model's validity), and the exception a measurement raised
    (``failed``; auto never counts such a row as support)."""
    t = table[table["rung"].fillna("") != ""].copy()
    failed = t["failed"].fillna("") != ""
    every = t[(t["coupling_every"] == 1) & t["pressure_tol_pc"].isna()]
    model = every.set_index(["n", "case", "backend"])["err_max_u"]
    t["model_err_max_u"] = [
        model.get((n, c, b), np.nan)
        for n, c, b in zip(t["n"], t["case"], t["backend"], strict=True)
    ]
    unstable = t["unstable"].astype("boolean").fillna(False).astype(bool)
    # a run whose mechanics stopped past the model's validity said it left its
    # model, as an unstable one does: auto climbs from it at run time (jobs/run.py)
    col = "mechanics_stopped_at_event"
    stopped = t[col].notna() if col in t else False
    t["flagged"] = failed | unstable | stopped
    t["same_deformed"] = t["same_deformed"].astype("boolean").fillna(False).astype(bool)
    ref = table[table["is_reference"].astype(bool)].set_index(["n", "case"])
    at = pd.MultiIndex.from_arrays([t["n"], t["case"]])
    t["reference_max_displacement_m"] = ref["max_displacement_m"].reindex(at).to_numpy()
    t["reference_deformed"] = ref["deformed"].reindex(at).to_numpy()
    cols = [
        "case",
        "n",
        "load_regime",
        "rung",
        "method",
        "coupling_every",
        "pressure_tol_pc",
        "conductance_tol",
        "err_max_u",
        "model_err_max_u",
        "same_deformed",
        "flagged",
        "wall_s",
        "max_displacement_m",
        "deformed",
        "reference",
        "reference_interval",
        "reference_converged",
        "reference_change",
        "reference_dem_tol",
        "reference_max_displacement_m",
        "reference_deformed",
        "failed",
    ]
    t["failed"] = t["failed"].fillna("")
    return t[cols].reset_index(drop=True)


def best_per_regime(table: pd.DataFrame, tolerance: float = 0.05) -> pd.DataFrame:
    """The fastest method within ``tolerance`` error of the reference, per lattice
    size and case."""
    valid = table["valid"] if "valid" in table else True
    ok = table[(table["failed"] == "") & valid & (table["error"] <= tolerance)]
    idx = ok.groupby(["n", "case"], sort=False)["wall_s"].idxmin()
    cols = ["n", "case", "regime", "method", "wall_s", "error", "err_max_u", "reference_wall_s"]
    return ok.loc[idx, cols].reset_index(drop=True)
