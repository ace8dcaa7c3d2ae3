"""The fracturing cases followed on `contact` and on LIGGGHTS (issue 22's n = 20 line):
S6, S8, S16 and S29, coupled every 25 events, ``[run] rebuild = "triangulation"``,
LIGGGHTS at ``[dem] unbalanced_tol`` 1e-5 (its converged tolerance).

Per case and backend: valid, the validity reasons, fractured, rebuilds, max |u|,
breakthrough saturation, wall time; per case the relative differences of contact
against LIGGGHTS and whether they are within 10 % with the same fractured verdict
(on cases both backends end inside validity).  A run that raises is a row with
its error.  Prints a table and writes docs/data/bench_fracture_dem.csv.

    python benchmarks/bench_fracture_dem.py [--n 20] [--cases S6 S8 S16 S29]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from _common import write_rows

import hmpnm
from hmpnm.case import paper

DEM_TOL = 1e-5


def _one(label: str, n: int, backend: str) -> dict:
    case = paper(label).replace(**{"network.n": n, "run.rebuild": "triangulation"})
    if backend != "contact":
        case = case.replace(**{"dem.unbalanced_tol": DEM_TOL})
    t0 = time.perf_counter()
    row = {"case": label, "n": n, "backend": backend}
    try:
        s = hmpnm.run(case, backend=backend, coupling_every=25).summary
    except Exception as exc:  # a row says what was raised
        return {**row, "failed": f"{type(exc).__name__}: {str(exc)[:200]}",
                "wall_s": time.perf_counter() - t0}  # fmt: skip
    return {
        **row, "valid": s["valid"], "reasons": " | ".join(s["validity_reasons"]),
        "fractured": s["fractured"], "rebuilds": s["rebuild"]["count"],
        "max_u_mm": 1e3 * s["max_displacement_m"], "saturation": s["saturation_at_breakthrough"],
        "wall_s": time.perf_counter() - t0, "failed": "",
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--cases", nargs="+", default=["S6", "S8", "S16", "S29"])
    ap.add_argument("--out", type=Path, default=Path("docs/data/bench_fracture_dem.csv"))
    a = ap.parse_args(argv)
    rows = []
    for label in a.cases:
        c, d = _one(label, a.n, "contact"), _one(label, a.n, "liggghts")
        for r in (c, d):
            rows.append(r)
            print({k: v for k, v in r.items() if k != "reasons"}, flush=True)
        if not c["failed"] and not d["failed"] and c["valid"] and d["valid"]:
            du = c["max_u_mm"] / d["max_u_mm"] - 1 if d["max_u_mm"] > 0 else float("nan")
            ds = c["saturation"] / d["saturation"] - 1
            ok = abs(du) <= 0.10 and abs(ds) <= 0.10 and c["fractured"] == d["fractured"]
            rows.append({"case": label, "n": a.n, "backend": "contact vs liggghts",
                         "max_u_rel": du, "saturation_rel": ds, "within_10pct": ok})  # fmt: skip
            print(rows[-1], flush=True)
    write_rows(rows, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
