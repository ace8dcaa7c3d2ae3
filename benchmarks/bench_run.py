"""Coupled-run speed: paper cases on the spring backend, every-event coupling.

Prints a table and writes benchmarks/results/bench_run.csv: events, wall time,
time per event split into flow and mechanics, for each case and conductance
tolerance (0 = exact refactorization at every coupling step).  Warm (one
untimed run first), best of 3.

The unit: one SciPy SuperLU factorization and solve of the case network's pressure
matrix (its Laplacian with the outlets held), timed in this process (best of 50), so
that ``wall / superlu`` compares runs on machines of other speeds or under other load
(issue 14's goal: S17 at n = 50, exact every-event coupling, <= 220 units).

    python benchmarks/bench_run.py [--cases S17 S48] [--n 50] [--tols 0 0.01]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _common import best_of, write_rows

import hmpnm
from hmpnm import network
from hmpnm.case import paper
from hmpnm.flow import throat_conductance


def superlu_unit(case) -> float:
    """Best-of-50 seconds of one SuperLU factor + solve of the case's pressure matrix."""
    import scipy.sparse.linalg as spla

    net = network.from_case(case)
    g = throat_conductance(net, case.fluids.defending_viscosity_Pa_s)
    a = network.laplacian(net.throat_conns, g, net.n_pores, net.outlets)
    b = np.zeros(net.n_pores)
    b[net.inlet] = case.injection.rate_m3_per_s
    t, _ = best_of(lambda: spla.splu(a).solve(b), repeat=50, warmup=3)
    return t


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
        unit = superlu_unit(case)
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
                    "superlu_unit_s": unit,
                    "wall_over_superlu": t / unit,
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
        f"{'case':<5} {'tol':>6} {'events':>6} {'wall s':>7} {'LU ms':>6} {'wall/LU':>7} "
        f"{'flow us/ev':>10} {'mech us/ev':>10} {'max|u| mm':>9}"
    )
    for r in rows:
        print(
            f"{r['case']:<5} {r['conductance_tol']:>6g} {r['events']:>6} {r['wall_s']:>7.3f} "
            f"{1e3 * r['superlu_unit_s']:>6.2f} {r['wall_over_superlu']:>7.0f} "
            f"{r['flow_us_per_event']:>10.0f} {r['mechanics_us_per_event']:>10.0f} "
            f"{1e3 * r['max_displacement_m']:>9.4f}"
        )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
