"""The square lattice through the pack-derived network gives the landed summaries.

Runs the paper's cases (S1–S50 by default, n = 50) on spring (every event) and
contact (every 25 events) with whichever hmpnm is imported, and writes their
summary numbers to a CSV; with ``--against CSV`` (the same script's output from
the landed code) it prints every difference and the largest relative one.

    python benchmarks/bench_square_identity.py --out docs/data/square_identity.csv \
        --against docs/data/square_identity_landed.csv

docs/data/square_identity_landed.csv is this script run on the commit before the
packs (71482b6); docs/data/square_identity.csv on the pack-derived network
(printed: "100 runs, 0 differing values, largest relative difference 0").
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import pandas as pd

FIELDS = [
    "events",
    "saturation_at_breakthrough",
    "P_max_Pa",
    "max_displacement_m",
    "deformed",
    "fractured",
    "valid",
    "unstable",
    "mechanics_stopped_at_event",
]


def one(job: tuple[str, str, int]) -> dict:
    import hmpnm
    from hmpnm.case import paper
    from hmpnm.errors import HmpnmError

    cid, backend, n = job
    t0 = time.perf_counter()
    row: dict = {"case": cid, "backend": backend, "n": n}
    try:
        s = hmpnm.run(paper(cid).replace(**{"network.n": n}), backend=backend).summary
    except HmpnmError as exc:  # a solver failure is a row of its own, never a verdict
        row.update({k: None for k in FIELDS})
        row["error"] = f"{type(exc).__name__}: {exc}"[:300]
    else:
        row.update({k: s[k] for k in FIELDS})
        row["error"] = ""
    row["wall_s"] = time.perf_counter() - t0
    return row


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--against")
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--cases", default="")
    ap.add_argument("--backends", default="spring,contact")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    from hmpnm.case import paper_ids

    ids = a.cases.split(",") if a.cases else list(paper_ids())
    jobs = [(c, b, a.n) for b in a.backends.split(",") for c in ids]
    with ProcessPoolExecutor(a.workers) as pool:
        rows = list(pool.map(one, jobs))
    df = pd.DataFrame(rows)
    df["load"] = os.getloadavg()[0]
    df.to_csv(a.out, index=False)
    if not a.against:
        return 0
    ref = pd.read_csv(a.against).set_index(["case", "backend"])
    new = df.set_index(["case", "backend"])
    worst, differ = 0.0, 0
    for key in new.index:
        if isinstance(new.loc[key, "error"], str) and new.loc[key, "error"]:
            differ += 1
            print(f"{key[0]:>4} {key[1]:<8} raised: {new.loc[key, 'error']}")
            worst = float("inf")
            continue
        for f in FIELDS:
            x, y = new.loc[key, f], ref.loc[key, f]
            if pd.isna(x) and pd.isna(y):
                continue
            if isinstance(y, (bool,)) or f in ("deformed", "fractured", "valid", "unstable"):
                same = bool(x) == bool(y)
                rel = 0.0 if same else float("inf")
            else:
                same = float(x) == float(y)
                rel = abs(float(x) - float(y)) / max(abs(float(y)), 1e-300)
            if not same:
                differ += 1
                print(f"{key[0]:>4} {key[1]:<8} {f}: {y!r} -> {x!r} (rel {rel:.3g})")
            worst = max(worst, rel)
    print(f"{len(new)} runs, {differ} differing values, largest relative difference {worst:.3g}")
    return 0 if differ == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
