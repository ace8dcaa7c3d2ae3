"""`--fidelity auto` against the chart's converged DEM reference, on the chart's cases.

For each case of the speed–accuracy chart (n = 20): the reference ladder of
hmpnm.studies.speed_accuracy (LIGGGHTS, coupling interval halved from 25
events until max |u| moves < 2 %, relaxed to ``[dem] unbalanced_tol`` 1e-5),
then auto, the reference run again, auto again — alternated in this process,
the faster of each pair kept.  Checks
what auto must keep: the reference's deformed verdict, max |u| within 10 %,
and a wall time at least 2× below the reference run's.  Prints the table and
the load average, writes docs/data/bench_fidelity.csv.

    python benchmarks/bench_fidelity.py [--cases S30,S3,S16,S17,S1] [--n 20]
        [--reference-dem-tol 1e-5] [--out CSV]

Auto runs the case as a user would, at its own ``[dem] unbalanced_tol`` (1e-3)
when it climbs to DEM.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import pandas as pd

from hmpnm.case import paper
from hmpnm.jobs.run import run
from hmpnm.studies.speed_accuracy import (
    CASES,
    REF_DEM_TOL,
    converged_reference,
    reference_engine,
)

MAX_U_TOL = 0.10
SPEEDUP_GOAL = 2.0


def _timed(case, **kw):
    t0 = time.perf_counter()
    res = run(case, **kw)
    return res, time.perf_counter() - t0


def compare_case(cid: str, n: int, engine: str, dem_tol: float = REF_DEM_TOL) -> dict:
    """One row: the converged reference (its DEM runs at ``[dem] unbalanced_tol``
    ``dem_tol``) against auto, both timed twice, alternated."""
    case = paper(cid).replace(**{"network.n": n})
    ref = converged_reference(case, engine, dem_tol=dem_tol)
    r = ref["result"].summary
    ref_kw = {"backend": engine, "coupling_every": ref["interval"], "refine_coupling": False}
    auto1, a1 = _timed(case, fidelity="auto")
    _, r2 = _timed(ref["case"], **ref_kw)
    auto2, a2 = _timed(case, fidelity="auto")
    s, f = auto2.summary, auto2.summary["fidelity"]
    u_ref, u = r["max_displacement_m"], s["max_displacement_m"]
    err = abs(u - u_ref) / max(u_ref, 1e-30)
    ref_wall, auto_wall = min(ref["wall_s"], r2), min(a1, a2)
    return {
        "case": cid,
        "n": n,
        "load_regime": f["load_regime"],
        "reference": ref["label"],
        "reference_converged": ref["converged"],
        "reference_change": ref["change"],
        "reference_note": ref["note"],
        "reference_dem_tol": ref["dem_tol"],
        "reference_dem_tol_note": ref["dem_tol_note"],
        "reference_max_u_mm": 1e3 * u_ref,
        "reference_deformed": bool(r["deformed"]),
        "auto_backend": f["backend"],
        "auto_rung": f["rung"],
        "auto_escalated": f.get("escalated", ""),
        "auto_dem_tol": case.dem.unbalanced_tol if f["rung"] == "dem" else float("nan"),
        "auto_max_u_mm": 1e3 * u,
        "auto_deformed": bool(s["deformed"]),
        "auto_same_as_first": auto1.summary["max_displacement_m"] == u,
        "rel_err_max_u": err,
        "reference_wall_s": ref_wall,
        "auto_wall_s": auto_wall,
        "speedup": ref_wall / auto_wall,
        "same_deformed": bool(s["deformed"]) == bool(r["deformed"]),
        "max_u_ok": err <= MAX_U_TOL,
        "speed_ok": ref_wall / auto_wall >= SPEEDUP_GOAL,
        "auto_reason": f["reason"],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default=",".join(c for c, _ in CASES))
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--reference-dem-tol", type=float, default=REF_DEM_TOL)
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent.parent / "docs" / "data" / "bench_fidelity.csv",
    )
    args = parser.parse_args(argv)
    engine = reference_engine()
    if engine is None:
        print("needs a DEM engine (LIGGGHTS or YADE) for the reference", file=sys.stderr)
        return 2
    load0 = os.getloadavg()[0]
    rows = []
    for cid in args.cases.split(","):
        rows.append(compare_case(cid, args.n, engine, args.reference_dem_tol))
        print(f"{cid}: done", file=sys.stderr, flush=True)
    t = pd.DataFrame(rows)
    t["load_average_1min"] = f"{load0:.1f}-{os.getloadavg()[0]:.1f}"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    t.to_csv(args.out, index=False)
    cols = [
        "case",
        "load_regime",
        "reference",
        "reference_converged",
        "reference_max_u_mm",
        "auto_backend",
        "auto_max_u_mm",
        "rel_err_max_u",
        "same_deformed",
        "reference_wall_s",
        "auto_wall_s",
        "speedup",
    ]
    print(t[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    ok = t["same_deformed"] & t["max_u_ok"] & t["speed_ok"]
    print(
        f"verdicts equal on {int(t['same_deformed'].sum())} of {len(t)}; max |u| within "
        f"{100 * MAX_U_TOL:g} % on {int(t['max_u_ok'].sum())}; ≥ {SPEEDUP_GOAL:g}× faster on "
        f"{int(t['speed_ok'].sum())}; load average {load0:.1f} → {os.getloadavg()[0]:.1f}"
    )
    if not ok.all():
        print("NOT met:", ", ".join(t.loc[~ok, "case"]))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0 if ok.all() else 1


if __name__ == "__main__":
    sys.exit(main())
