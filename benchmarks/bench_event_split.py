"""Where a coupled run's time goes, per event: CPU time of its parts.

Runs a paper case (spring backend, every-event coupling, warm: one untimed run
first) in a child process per tree and times, by wrapping them, the flow
engine's refactorization (``DynamicDrainage._refactor``), its event search
(``DynamicDrainage.step``), the radius update to conductances
(``DynamicDrainage._set_geometry``) and the throat radii from grain positions;
the backend's own time is the run summary's mechanics wall time scaled to CPU
time; "rest" is everything else (the coupling loop, forces, bookkeeping).  CPU
time (``time.process_time``) because the shared machine's other processes
inflate wall time several-fold.  With ``--baseline TREE`` the same in a child of
that tree, alternating, best of ``--pairs`` per tree.

Prints a table (µs per event) and writes benchmarks/results/bench_event_split.csv.

    python benchmarks/bench_event_split.py [--case S17] [--n 50] [--baseline /work/main]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import write_rows

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("factor", "event search", "radii to conductances", "throat radii", "mechanics", "rest")
CHILD = """
import json, sys, time
import hmpnm
from hmpnm.coupling import loop as cp
from hmpnm.case import paper
from hmpnm.flow import dynamic
cid, n = sys.argv[1], int(sys.argv[2])
acc = {}
def wrap(obj, name, key):
    f = getattr(obj, name)
    def g(*a, **k):
        t = time.process_time()
        r = f(*a, **k)
        acc[key] = acc.get(key, 0.0) + time.process_time() - t
        return r
    setattr(obj, name, g)
D = dynamic.DynamicDrainage
wrap(D, "_refactor", "factor")
wrap(D, "step", "event search")
wrap(D, "_set_geometry", "radii to conductances")
rule = cp.radius_rule
def timed_rule(*a, **k):
    f = rule(*a, **k)
    def g(x):
        t = time.process_time()
        r = f(x)
        acc["throat radii"] = acc.get("throat radii", 0.0) + time.process_time() - t
        return r
    return g
cp.radius_rule = timed_rule
case = paper(cid).replace(**{"network.n": n})
hmpnm.run(case, backend="spring", coupling_every=1)
acc.clear()
c0, t0 = time.process_time(), time.perf_counter()
res = hmpnm.run(case, backend="spring", coupling_every=1)
cpu, wall = time.process_time() - c0, time.perf_counter() - t0
ev = res.summary["events"]
acc["mechanics"] = res.summary["wall_time_s"]["mechanics"] * cpu / wall
acc["rest"] = cpu - sum(acc.values())
print(json.dumps({"events": ev, "cpu_s": cpu, "wall_s": wall,
                  **{k: 1e6 * v / ev for k, v in acc.items()}}))
"""


def in_child(tree: Path, args: list[str], cache: str | None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    if cache:
        env["NUMBA_CACHE_DIR"] = cache
    out = subprocess.run(
        [sys.executable, "-c", CHILD, *args], env=env, capture_output=True, text=True, check=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="S17")
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--baseline", type=Path)
    parser.add_argument("--pairs", type=int, default=2)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_event_split.csv"
    )
    args = parser.parse_args(argv)
    trees = [("this tree", ROOT, None)]
    if args.baseline is not None:
        trees.append(("baseline", args.baseline, tempfile.mkdtemp(prefix="split_cache_")))
    runs: dict[str, list[dict]] = {name: [] for name, _, _ in trees}
    for _ in range(args.pairs):
        for name, tree, cache in trees:
            runs[name].append(in_child(tree, [args.case, str(args.n)], cache))
    rows = []
    for name, tree, _ in trees:
        best = min(runs[name], key=lambda r: r["cpu_s"])
        rows.append({"tree": name, "path": str(tree), "case": args.case, "n": args.n,
                     **best, "load_average": os.getloadavg()[0]})  # fmt: skip
    write_rows(rows, args.out)
    print(f"{'tree':<10} {'events':>6} {'cpu s':>6} " + " ".join(f"{p:>12.12}" for p in PARTS))
    for r in rows:
        print(
            f"{r['tree']:<10} {r['events']:>6} {r['cpu_s']:>6.2f} "
            + " ".join(f"{r[p]:>12.0f}" for p in PARTS)
        )
    print("(µs of CPU per event)", file=sys.stderr)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
