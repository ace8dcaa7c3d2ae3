"""The spring study of ``hmpnm reproduce`` (S1–S50, n = 50, spring every event) case by
case: each case's wall and CPU (process) seconds, one run each in one process, after
one warm-up run of S1; their sums, and the sums over ``--workers`` (the study's sweep
cannot take less than Σ CPU / workers on an idle machine with that many cores, nor
less than its largest case).

With ``--baseline PATH`` (another hmpnm source tree, e.g. main's) the same cases run
there at the same time in a child process (``PYTHONPATH=PATH``), so both see the same
load (two processes: the two workers of a reproduce); rows are labelled ``--label``
and ``baseline``.  The machine's 1-minute load average is recorded at each case, and
each case's summary numbers (bench_square_identity.py's fields: compare them with
docs/data/square_identity_landed.csv).

    python benchmarks/bench_spring_study.py [--cases S1 S2 ...] [--workers 2]
        [--baseline /path/to/main/tree] [--label branch] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from _common import write_rows
from bench_square_identity import FIELDS

import hmpnm
from hmpnm.case import paper, paper_ids

DATA = Path(__file__).resolve().parents[1] / "docs/data"


def measure(cases: list[str], n: int) -> list[dict]:
    """One spring run per case (seconds, after a warm-up of the first case)."""
    hmpnm.run(paper(cases[0]).replace(**{"network.n": n}), backend="spring")
    rows = []
    for cid in cases:
        case = paper(cid).replace(**{"network.n": n})
        load = os.getloadavg()[0]
        c0, t0 = time.process_time(), time.perf_counter()
        s = hmpnm.run(case, backend="spring").summary
        rows.append({
            "case": cid, "n": n, "events": s["events"],
            "coupling_steps": s["coupling_steps"],
            "factorizations": s["solver"]["flow_factorizations"],
            "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
            **{k: s[k] for k in FIELDS}, "load_average_1min": load,
        })  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", nargs="+")
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--baseline", type=Path)
    ap.add_argument("--label", default="branch")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=DATA / "bench_spring_study.csv")
    a = ap.parse_args()
    cases = a.cases or list(paper_ids())
    if a.child:
        print(json.dumps(measure(cases, a.n)))
        return
    child = None
    if a.baseline is not None:
        env = {**os.environ, "PYTHONPATH": str(a.baseline)}
        cmd = [sys.executable, __file__, "--child", "--n", str(a.n), "--cases", *cases]
        child = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True)
    results = {a.label: measure(cases, a.n)}
    if child is not None:
        out, _ = child.communicate()
        if child.returncode != 0:
            raise SystemExit(f"baseline child failed ({child.returncode})")
        results["baseline"] = json.loads(out.strip().splitlines()[-1])
    rows = []
    when = time.strftime("%Y-%m-%d %H:%M")
    for label, part in results.items():
        for r in part:
            rows.append({"label": label, **r, "measured_at": when})
        wall, cpu = sum(r["wall_s"] for r in part), sum(r["cpu_s"] for r in part)
        big = max(r["cpu_s"] for r in part)
        rows.append({
            "label": label, "case": "total", "n": a.n,
            "events": sum(r["events"] for r in part), "wall_s": wall, "cpu_s": cpu,
            "workers": a.workers, "cpu_per_worker_s": max(cpu / a.workers, big),
            "load_average_1min": sum(r["load_average_1min"] for r in part) / len(part),
            "measured_at": when,
        })  # fmt: skip
        print(
            f"{label:<9} {len(part)} cases: Σ wall {wall:7.1f} s  Σ CPU {cpu:7.1f} s  "
            f"Σ CPU / {a.workers} workers {max(cpu / a.workers, big):6.1f} s  (largest case "
            f"{big:.2f} s CPU; mean load {rows[-1]['load_average_1min']:.1f})"
        )
    print(f"wrote {write_rows(rows, a.out)}")


if __name__ == "__main__":
    main()
