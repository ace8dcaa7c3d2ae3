"""The fracturing cases followed by the network (issue 22): S8 and S16 on `contact`,
coupled every 25 events, with ``[run] rebuild = "triangulation"``, against S17 on
`contact` at the same n (the cost baseline, in this one process).

Per run: events, breakthrough, rebuilds, the largest grain travel (over its
diameter), max |u|, breakthrough saturation, where and why the mechanics stopped,
whether the run is inside the validity of a following network (every validity
reason, if any, is one of the two grain-travel limits that
:func:`~hmpnm.physics.validity.following_limits` drops), and the wall times.

    python benchmarks/bench_fracture.py [--n 20 50] [--cases S8 S16]
        [--out docs/data/bench_fracture.csv]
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
from hmpnm.errors import MechanicsDidNotConverge

#: The two validity lines a following network does not have (physics.validity).
TRAVEL = ("of the domain", "grain diameters")


def _row(label: str, n: int, rebuild: str) -> dict:
    case = paper(label).replace(**{"network.n": n, "run.rebuild": rebuild})
    t0 = time.perf_counter()
    try:
        r = hmpnm.run(case, backend="contact", coupling_every=25)
    except MechanicsDidNotConverge as exc:  # a solver failure is a row, never an outcome
        return {"case": label, "n": n, "rebuild": rebuild, "failed": str(exc)[:300],
                "total_s": time.perf_counter() - t0, "load": os.getloadavg()[0]}  # fmt: skip
    total = time.perf_counter() - t0
    s = r.summary
    reasons = s["validity_reasons"]
    other = [w for w in reasons if not any(t in w for t in TRAVEL)]
    return {
        "case": label, "n": n, "rebuild": rebuild, "events": s["events"],
        "breakthrough": r.outcome.breakthrough, "rebuilds": s["rebuild"]["count"],
        "final_pores": s["rebuild"]["final_pores"],
        "flowing_solves": s["rebuild"].get("flowing_solves"),
        "max_travel_over_diameter": s["rebuild"]["max_grain_travel_over_diameter"],
        "max_u_mm": 1e3 * s["max_displacement_m"], "saturation": s["saturation_at_breakthrough"],
        "fractured": s["fractured"], "unstable": s["unstable"],
        "mechanics_stopped_at": s["mechanics_stopped_at_event"],
        "valid_following": not other, "reasons": " | ".join(other),
        "total_s": total, "flow_s": s["wall_time_s"]["flow"],
        "mechanics_s": s["wall_time_s"]["mechanics"], "load": os.getloadavg()[0],
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[20, 50])
    ap.add_argument("--cases", nargs="+", default=["S8", "S16"])
    ap.add_argument("--out", type=Path, default=Path("docs/data/bench_fracture.csv"))
    a = ap.parse_args(argv)
    hmpnm.run(paper("S17").replace(**{"network.n": 8}), backend="contact")  # warm kernels
    rows = []
    for n in a.n:
        rows.append(_row("S17", n, "off"))
        print(rows[-1], flush=True)
        base = rows[-1]["total_s"]
        for label in a.cases:
            rows.append(_row(label, n, "triangulation"))
            rows[-1]["cost_over_S17"] = rows[-1]["total_s"] / base
            print(rows[-1], flush=True)
    write_rows(rows, a.out)
    cols = ["case", "n", "events", "rebuilds", "max_travel_over_diameter", "max_u_mm"]
    cols += ["saturation", "mechanics_stopped_at", "valid_following", "total_s"]
    print(" ".join(f"{c:>12.12}" for c in cols))
    for r in rows:
        print(" ".join(f"{r.get(c, ''):>12.4g}" if isinstance(r.get(c), float)
                       else f"{r.get(c, '')!s:>12.12}" for c in cols))  # fmt: skip
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
