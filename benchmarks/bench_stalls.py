"""Where contact's relaxation stalls: each run with the fallbacks after a stall —
"none" (``active_set`` off, ``dynamic_steps`` 0), "active" (the active-set Newton
only) and "dynamic" (the active set, then the damped dynamics: the default) — at
the CPU's own SIMD level and pinned to AVX2.

A row is one ``hmpnm.run`` on `contact` (the case's default coupling, every 25
events) in a child process, so that the SIMD level can be set before numpy loads:
"native" (numpy's and OpenBLAS's dispatch as the machine gives it; AVX-512 where
the CPU has it) or "avx2" (``NPY_DISABLE_CPU_FEATURES`` off the AVX-512 targets,
``OPENBLAS_CORETYPE=Haswell``, as scripts/test.sh sets for the suite).  Per row:
the outcome (valid, unstable, or the named solver error with its event), max |u|,
the stalls settled, CPU seconds, the commit measured.  ``--keep`` keeps the rows
of an earlier CSV that this run does not measure again (same case, n, pack,
rebuild, fallback, SIMD level).

    python benchmarks/bench_stalls.py [--jobs S48:50 S29:20 S16:50:rebuild S48:19:random]
        [--fallbacks none active dynamic] [--simd native avx2] [--workers 2]
        [--keep] [--out docs/data/bench_stalls.csv]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from _common import write_rows

COMMIT = subprocess.run(
    ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
).stdout.strip()

AVX2 = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL "
    "AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "Haswell",
}
CHILD = r"""
import json, sys, time
import hmpnm
from hmpnm.case import paper
from hmpnm.errors import HmpnmError
try:
    from numpy._core._multiarray_umath import __cpu_features__ as f
except ImportError:
    from numpy.core._multiarray_umath import __cpu_features__ as f
label, n, pack, rebuild, fallback = sys.argv[1:6]
options = {"active_set": fallback != "none", "dynamic_steps": 20000 if fallback == "dynamic" else 0}
case = paper(label).replace(**{"network.n": int(n), "network.pack": pack, "run.rebuild": rebuild})
row = {"numpy_avx512": bool(f.get("AVX512_SKX"))}
c0 = time.process_time()
try:
    s = hmpnm.run(case, backend="contact", backend_options=options).summary
    row.update(outcome="valid" if s["valid"] else ("unstable" if s["unstable"] else "outside"),
               events=s["events"], max_u_m=s["max_displacement_m"],
               unstable_at=(s["unstable_at"][0]["event"] if s["unstable_at"] else None),
               stalls_settled=s["solver"]["mechanics_stalls_settled"],
               saddles_left=s["solver"]["mechanics_saddles_left"],
               factorization=s["solver"]["mechanics_factorization"])
except HmpnmError as exc:
    row.update(outcome=type(exc).__name__, error=str(exc)[:240])
row["cpu_s"] = time.process_time() - c0
print("ROW " + json.dumps(row))
"""


def one(job: tuple[str, str, str, str, str, str]) -> dict:
    label, n, pack, rebuild, fallback, simd = job
    env = dict(os.environ, **(AVX2 if simd == "avx2" else {}))
    if simd == "native":
        for k in AVX2:
            env.pop(k, None)
    out = subprocess.run(
        [sys.executable, "-c", CHILD, label, n, pack, rebuild, fallback],
        capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    found = [ln for ln in out.stdout.splitlines() if ln.startswith("ROW ")]
    row = {"case": label, "n": int(n), "pack": pack, "rebuild": rebuild,
           "fallback": fallback, "simd": simd, "measured_at": COMMIT}  # fmt: skip
    if not found:
        row.update(outcome="crashed", error=out.stderr[-240:])
        return row
    row.update(json.loads(found[-1][4:]))
    if row.get("error"):
        at = re.search(r"at event (\d+)", row["error"])
        row["error_event"] = int(at.group(1)) if at else None
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", nargs="+", default=["S48:50", "S29:20", "S16:50:rebuild"])
    ap.add_argument("--fallbacks", nargs="+", default=["none", "active", "dynamic"])
    ap.add_argument("--simd", nargs="+", default=["native", "avx2"])
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("docs/data/bench_stalls.csv"))
    a = ap.parse_args(argv)
    jobs = []
    for spec in a.jobs:
        parts = spec.split(":")
        label, n = parts[0], parts[1]
        pack = next((p for p in parts[2:] if p in ("square", "hexagonal", "random")), "square")
        rebuild = "triangulation" if "rebuild" in parts[2:] else "off"
        for simd in a.simd:
            for fallback in a.fallbacks:
                jobs.append((label, n, pack, rebuild, fallback, simd))
    with ThreadPoolExecutor(a.workers) as pool:
        rows = list(pool.map(one, jobs))
    if a.keep and a.out.exists():
        key = ("case", "n", "pack", "rebuild", "fallback", "simd")
        new = {tuple(str(r[k]) for k in key) for r in rows}
        with open(a.out, newline="") as fh:
            old = [r for r in csv.DictReader(fh) if tuple(r[k] for k in key) not in new]
        rows = old + rows
    write_rows(rows, a.out)
    cols = ["case", "n", "pack", "rebuild", "simd", "fallback", "outcome", "error_event", "events"]
    cols += ["max_u_m", "stalls_settled", "cpu_s"]
    print(" ".join(f"{c:>13.13}" for c in cols))
    for r in rows:
        print(" ".join(f"{r.get(c, '')!s:>13.13}" for c in cols))
    return 0


if __name__ == "__main__":
    sys.exit(main())
