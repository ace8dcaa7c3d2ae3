"""Where a contact sweep's time goes: each paper case on contact (its default
coupling, every 25 events; n = 50), one after the other in this process.

Prints the slowest cases and the share of the packs that lose stability, and
writes docs/data/bench_contact_sweep.csv (case, wall, flow and mechanics
seconds, events, coupling steps, unstable, where the mechanics stopped, valid).

    python benchmarks/bench_contact_sweep.py [--out PATH]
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
    a = ap.parse_args()
    rows = []
    for i in range(1, 51):
        t0 = time.perf_counter()
        s = hmpnm.run(paper(f"S{i}"), backend="contact").summary
        w = s["wall_time_s"]
        rows.append(
            {
                "case": f"S{i}",
                "wall_s": time.perf_counter() - t0,
                "flow_s": w["flow"],
                "mechanics_s": w["mechanics"],
                "events": s["events"],
                "coupling_steps": s["coupling_steps"],
                "unstable": s["unstable"],
                "mechanics_stopped_at_event": s["mechanics_stopped_at_event"],
                "valid": s["valid"],
                "load_average_1min": os.getloadavg()[0],
            }
        )
    total = sum(r["wall_s"] for r in rows)
    lost = [r for r in rows if r["unstable"]]
    for r in sorted(rows, key=lambda r: -r["wall_s"])[:8]:
        print(f"{r['case']:>4} {r['wall_s']:7.2f} s  unstable={r['unstable']}  valid={r['valid']}")
    share = sum(r["wall_s"] for r in lost)
    print(f"total {total:.1f} s; the {len(lost)} packs that lose stability {share:.1f} s")
    print(f"wrote {write_rows(rows, a.out)}")


if __name__ == "__main__":
    main()
