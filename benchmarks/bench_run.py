"""Coupled-run speed: paper cases on the spring backend, every-event coupling.

Prints a table and writes benchmarks/results/bench_run.csv: events, wall time,
time per event split into flow and mechanics, for each case and conductance
tolerance (0 = exact refactorization at every coupling step).  Warm (one
untimed run first), best of 3.

The unit: one SciPy SuperLU factorization and solve of the case network's pressure
matrix (its Laplacian with the outlets held), timed in this process (best of 50), so
that ``wall / superlu`` compares runs on machines of other speeds or under other load
(issue 14's goal: S17 at n = 50, exact every-event coupling, <= 220 units).

With ``--baseline TREE`` (e.g. the main checkout) each case instead runs in child
processes, alternating: this tree, then TREE, ``--pairs`` times; the table gives each
tree's best wall time, their ratio, and whether max |u|, saturation and P_max agree
within 1e-9 (relative) and the invasion order is the same.  The baseline's numba
cache goes to a temporary folder (TREE is not written to).

    python benchmarks/bench_run.py [--cases S17 S48] [--n 50] [--tols 0 0.01]
    python benchmarks/bench_run.py --cases S17 --tols 0 --baseline /work/main
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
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


ROOT = Path(__file__).resolve().parents[1]
CHILD = """
import hashlib, json, sys, time
import numpy as np
import hmpnm
from hmpnm.case import paper
cid, n, tol, repeat = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
hmpnm.run(paper(cid).replace(**{"network.n": 10}))
case = paper(cid).replace(**{"network.n": n})
hmpnm.run(case, conductance_tol=tol)
best = cpu = float("inf")
for _ in range(repeat):
    t0, c0 = time.perf_counter(), time.process_time()
    res = hmpnm.run(case, conductance_tol=tol)
    best = min(best, time.perf_counter() - t0)
    cpu = min(cpu, time.process_time() - c0)
s = res.summary
order = np.asarray(res.outcome.invasion_event, dtype=np.int64)
print(json.dumps({"wall_s": best, "cpu_s": cpu, "events": s["events"],
    "flow_s": s["wall_time_s"]["flow"], "mechanics_s": s["wall_time_s"]["mechanics"],
    "max_displacement_m": s["max_displacement_m"],
    "saturation": s["saturation_at_breakthrough"], "P_max_Pa": s["P_max_Pa"],
    "order_sha": hashlib.sha1(order.tobytes()).hexdigest()}))
"""


def in_child(tree: Path, args: list[str], cache: str | None) -> dict:
    """Run CHILD with ``tree`` first on the path; its JSON line."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    if cache:
        env["NUMBA_CACHE_DIR"] = cache
    out = subprocess.run(
        [sys.executable, "-c", CHILD, *args], env=env, capture_output=True, text=True, check=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def compare(args) -> int:
    """This tree against ``args.baseline`` in alternating child processes."""
    rows = []
    cache = tempfile.mkdtemp(prefix="bench_run_baseline_cache_")
    for cid in args.cases:
        for tol in args.tols:
            child_args = [cid, str(args.n), str(tol), str(args.repeat)]
            new, old = [], []
            for _ in range(args.pairs):
                new.append(in_child(ROOT, child_args, None))
                old.append(in_child(args.baseline, child_args, cache))
            a, b = min(new, key=lambda r: r["wall_s"]), min(old, key=lambda r: r["wall_s"])
            rel = {
                k: abs(a[k] - b[k]) / abs(b[k])
                for k in ("max_displacement_m", "saturation", "P_max_Pa")
            }
            rows.append({
                "case": cid, "n": args.n, "conductance_tol": tol, "events": a["events"],
                "wall_s": a["wall_s"], "baseline_wall_s": b["wall_s"],
                "ratio": a["wall_s"] / b["wall_s"],
                "cpu_s": min(r["cpu_s"] for r in new),
                "baseline_cpu_s": min(r["cpu_s"] for r in old),
                "cpu_ratio": min(r["cpu_s"] for r in new) / min(r["cpu_s"] for r in old),
                "walls_s": " ".join(f"{r['wall_s']:.3f}" for r in new),
                "baseline_walls_s": " ".join(f"{r['wall_s']:.3f}" for r in old),
                "max_rel_diff": max(rel.values()),
                "same_events": a["events"] == b["events"],
                "same_order": a["order_sha"] == b["order_sha"],
                "baseline": str(args.baseline), "load_average": os.getloadavg()[0],
            })  # fmt: skip
    write_rows(rows, args.out)
    print(f"{'case':<5} {'tol':>6} {'events':>6} {'new s':>7} {'base s':>7} {'ratio':>6} "
          f"{'cpu ratio':>9} {'max rel diff':>12} {'same order':>10}")  # fmt: skip
    for r in rows:
        print(
            f"{r['case']:<5} {r['conductance_tol']:>6g} {r['events']:>6} {r['wall_s']:>7.3f} "
            f"{r['baseline_wall_s']:>7.3f} {r['ratio']:>6.2f} {r['cpu_ratio']:>9.2f} "
            f"{r['max_rel_diff']:>12.1e} "
            f"{r['same_order']!s:>10}"
        )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["S17", "S48"])
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--tols", type=float, nargs="+", default=[0.0, 1e-2])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_run.csv"
    )
    parser.add_argument("--baseline", type=Path, help="another tree to compare against")
    parser.add_argument("--pairs", type=int, default=3, help="with --baseline")
    args = parser.parse_args(argv)
    if args.baseline is not None:
        return compare(args)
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
