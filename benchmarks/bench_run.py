"""Coupled-run speed: paper cases on the spring backend, every-event coupling.

Prints a table and writes benchmarks/results/bench_run.csv: events, wall time,
time per event split into flow and mechanics, for each case and conductance
tolerance (0 = exact refactorization at every coupling step).  Warm (one
untimed run first), best of 3.

    python benchmarks/bench_run.py [--cases S17 S48] [--n 50] [--tols 0 0.01]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from _common import best_of, write_rows

import hmpnm
from hmpnm.case import paper


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["S17", "S48"])
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--tols", type=float, nargs="+", default=[0.0, 1e-2])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_run.csv"
    )
    args = parser.parse_args(argv)
    rows = []
    for cid in args.cases:
        case = paper(cid).replace(**{"network.n": args.n})
        for tol in args.tols:
            t, result = best_of(
                lambda case=case, tol=tol: hmpnm.run(case, conductance_tol=tol), repeat=args.repeat
            )
            s = result.summary
            ev = s["events"]
            rows.append(
                {
                    "case": cid,
                    "n": args.n,
                    "backend": s["backend"],
                    "coupling_every": s["coupling"]["every_events"],
                    "conductance_tol": tol,
                    "events": ev,
                    "wall_s": t,
                    "flow_s": s["wall_time_s"]["flow"],
                    "mechanics_s": s["wall_time_s"]["mechanics"],
                    "us_per_event": 1e6 * t / ev,
                    "flow_us_per_event": 1e6 * s["wall_time_s"]["flow"] / ev,
                    "mechanics_us_per_event": 1e6 * s["wall_time_s"]["mechanics"] / ev,
                    "flow_factorizations": s["solver"]["flow_factorizations"],
                    "max_displacement_m": s["max_displacement_m"],
                    "saturation": s["saturation_at_breakthrough"],
                    "deformed": s["deformed"],
                }
            )
    write_rows(rows, args.out)
    print(
        f"{'case':<5} {'tol':>6} {'events':>6} {'wall s':>7} {'flow us/ev':>10} "
        f"{'mech us/ev':>10} {'max|u| mm':>9}"
    )
    for r in rows:
        print(
            f"{r['case']:<5} {r['conductance_tol']:>6g} {r['events']:>6} {r['wall_s']:>7.3f} "
            f"{r['flow_us_per_event']:>10.0f} {r['mechanics_us_per_event']:>10.0f} "
            f"{1e3 * r['max_displacement_m']:>9.4f}"
        )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
