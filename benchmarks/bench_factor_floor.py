"""The floor an exact every-event coupled run cannot go below: one refactorization
of the pressure matrix per coupled event.

For S17 at each n: the flow engine's own numeric refactorization of its pressure
matrix (``DynamicDrainage._refactor``: the supernodal Cholesky the coupled run
calls after every mechanics solve; best of ``--repeat``), SciPy's SuperLU factor +
solve of the same network's Laplacian (the unit of bench_run.py), and the events
of a coupled S17 run at that size (bench_growth's measured counts where given,
else 0.68 n², the measured fraction).  ``floor_s`` = events × refactorization: the
wall time of the factorizations alone, before any solve, event search or mechanics.
Issue 14's goals: n = 50 every event ≤ 1.0 s, n = 200 ≤ 60 s.

    python benchmarks/bench_factor_floor.py [--sizes 25 50 100 200] [--out PATH]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from _common import best_of, write_rows
from bench_run import superlu_unit

from hmpnm import network
from hmpnm.case import paper
from hmpnm.jobs.run import make_engine

#: Events of S17 (spring, every event) measured by bench_growth.py (docs/data/bench_growth.csv).
MEASURED_EVENTS = {25: 452, 50: 1768, 100: 6931}
GOALS_S = {50: 1.0, 200: 60.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[25, 50, 100, 200])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parents[1] / "docs/data/bench_factor_floor.csv",
    )
    a = ap.parse_args()
    rows = []
    for n in a.sizes:
        case = paper("S17").replace(**{"network.n": n})
        net = network.from_case(case)
        engine = make_engine(case, net)
        t_factor, _ = best_of(engine._refactor, repeat=a.repeat, warmup=2)
        unit = superlu_unit(case)
        events = MEASURED_EVENTS.get(n, round(0.68 * n * n))
        floor = events * t_factor
        rows.append(
            {
                "case": "S17",
                "n": n,
                "pores": net.n_pores,
                "refactor_ms": 1e3 * t_factor,
                "superlu_unit_ms": 1e3 * unit,
                "events": events,
                "events_measured": n in MEASURED_EVENTS,
                "floor_s": floor,
                "goal_s": GOALS_S.get(n, ""),
                "floor_over_goal": floor / GOALS_S[n] if n in GOALS_S else "",
                "load_average_1min": os.getloadavg()[0],
                "measured_at": time.strftime("%Y-%m-%d %H:%M"),
            }
        )
        r = rows[-1]
        print(
            f"n = {n:>3}  pores {r['pores']:>6}  refactor {r['refactor_ms']:8.3f} ms  "
            f"SuperLU {r['superlu_unit_ms']:8.3f} ms  events {events:>6}  "
            f"floor {floor:8.2f} s  goal {r['goal_s']}"
        )
    print(f"wrote {write_rows(rows, a.out)}")


if __name__ == "__main__":
    main()
