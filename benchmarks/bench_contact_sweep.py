"""Where a contact sweep's time goes: each paper case on contact (its default
coupling, every 25 events; n = 50), one after the other in this process, with
each factorization asked for (CHOLMOD and SuperLU alternately, case by case).

Prints the slowest cases and the share of the packs that lose stability per
factorization, and writes docs/data/bench_contact_sweep.csv (case,
factorization, wall, flow and mechanics seconds, events, coupling steps, max |u|,
unstable, where the mechanics stopped, valid).

    python benchmarks/bench_contact_sweep.py [--factorizations cholmod superlu]
        [--cases S1 S48] [--out PATH]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from _common import write_rows

import hmpnm
from hmpnm.case import paper


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(__file__).resolve().parents[1] / "docs/data/bench_contact_sweep.csv"
    ap.add_argument("--out", type=Path, default=default)
    ap.add_argument("--factorizations", nargs="+", default=["cholmod", "superlu"])
    ap.add_argument("--cases", nargs="+", default=[f"S{i}" for i in range(1, 51)])
    a = ap.parse_args()
    rows = []
    for cid in a.cases:
        for fac in a.factorizations:
            t0 = time.perf_counter()
            s = hmpnm.run(
                paper(cid), backend="contact", backend_options={"factorization": fac}
            ).summary
            w = s["wall_time_s"]
            rows.append(
                {
                    "case": cid,
                    "factorization": fac,
                    "wall_s": time.perf_counter() - t0,
                    "flow_s": w["flow"],
                    "mechanics_s": w["mechanics"],
                    "events": s["events"],
                    "coupling_steps": s["coupling_steps"],
                    "max_u_mm": 1e3 * s["max_displacement_m"],
                    "unstable": s["unstable"],
                    "mechanics_stopped_at_event": s["mechanics_stopped_at_event"],
                    "valid": s["valid"],
                    "load_average_1min": os.getloadavg()[0],
                }
            )
    for fac in a.factorizations:
        mine = [r for r in rows if r["factorization"] == fac]
        total = sum(r["wall_s"] for r in mine)
        lost = [r for r in mine if r["unstable"]]
        print(f"-- {fac}")
        for r in sorted(mine, key=lambda r: -r["wall_s"])[:8]:
            print(
                f"{r['case']:>4} {r['wall_s']:7.2f} s  unstable={r['unstable']}  "
                f"stopped at {r['mechanics_stopped_at_event']}  valid={r['valid']}"
            )
        share = sum(r["wall_s"] for r in lost)
        print(f"total {total:.1f} s; the {len(lost)} packs that lose stability {share:.1f} s")
    print(f"wrote {write_rows(rows, a.out)}")


if __name__ == "__main__":
    main()
