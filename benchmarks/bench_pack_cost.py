"""What a random pack costs against the square lattice (contact, every 25 events).

S17 on the square lattice at n = 50 and on a random pack of about 2 500 grains
(n = 49), one after the other ``--repeat`` times in this one process; the ratio
of the best totals (and of flow and mechanics).  A run makes its own pack (it
depends on the case's E* and σ'), so the random totals include making it;
``pack_make_s`` is that making timed alone, once, before the runs.

    python benchmarks/bench_pack_cost.py [--repeat 3] [--out docs/data/bench_pack_cost.csv]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from _common import write_rows

import hmpnm
from hmpnm.case import paper
from hmpnm.network import from_case


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--case", default="S17")
    ap.add_argument("--out", type=Path, default=Path("docs/data/bench_pack_cost.csv"))
    a = ap.parse_args(argv)
    cases = {
        "square n=50": paper(a.case).replace(**{"network.n": 50}),
        "random n=49": paper(a.case).replace(**{"network.n": 49, "network.pack": "random"}),
    }
    t0 = time.perf_counter()
    from_case(cases["random n=49"])
    make_s = time.perf_counter() - t0
    hmpnm.run(paper(a.case).replace(**{"network.n": 8}), backend="contact")  # warm kernels
    rows = []
    for k in range(a.repeat):
        for label, case in cases.items():
            t0 = time.perf_counter()
            s = hmpnm.run(case, backend="contact", coupling_every=25, refine_coupling=False).summary
            total = time.perf_counter() - t0
            rows.append(
                {
                    "repeat": k, "pack": label, "grains": s["network"]["grains"],
                    "pores": s["network"]["pores"], "events": s["events"],
                    "total_s": total, "flow_s": s["wall_time_s"]["flow"],
                    "mechanics_s": s["wall_time_s"]["mechanics"],
                    "max_u_mm": 1e3 * s["max_displacement_m"], "valid": s["valid"],
                    "pack_make_s": make_s if label.startswith("random") else 0.0,
                    "load": os.getloadavg()[0],
                }
            )  # fmt: skip
            print(rows[-1], flush=True)
    best = {
        lab: min((r for r in rows if r["pack"] == lab), key=lambda r: r["total_s"]) for lab in cases
    }
    sq, rn = best["square n=50"], best["random n=49"]
    for key in ("total_s", "flow_s", "mechanics_s"):
        print(f"{key}: random / square = {rn[key] / sq[key]:.2f}")
    rows.append({"pack": "ratio random/square (best)", **{
        k: rn[k] / sq[k] for k in ("total_s", "flow_s", "mechanics_s")}})  # fmt: skip
    write_rows(rows, a.out)
    print(f"pack made in {make_s:.2f} s (timed alone; each run makes it again); wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
