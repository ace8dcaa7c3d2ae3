"""DEM backends: wall time per coupling step, and the cost of coarse coupling.

For each installed DEM backend and lattice size: paper case S17 coupled every
K events; the wall time of the first relaxation and the median of the warm
ones (each after K events of load change), the run's total, and the run's
max |u| and breakthrough saturation against every-event spring.  Prints a
table and writes benchmarks/results/bench_dem.csv.

    python benchmarks/bench_dem.py [--backends yade liggghts] [--sizes 20 50] [--every 25]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from _common import write_rows

import hmpnm
from hmpnm.backends import get
from hmpnm.case import paper


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["yade", "liggghts"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 50])
    parser.add_argument("--every", type=int, nargs="+", default=[25])
    parser.add_argument("--case", default="S17")
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_dem.csv"
    )
    args = parser.parse_args(argv)
    rows = []
    for n in args.sizes:
        case = paper(args.case).replace(**{"network.n": n})
        ref = hmpnm.run(case, backend="spring", coupling_every=1).summary
        for name in args.backends:
            try:
                cls = get(name)
            except Exception as exc:
                print(f"skip {name}: {exc}", file=sys.stderr)
                continue
            if not cls.available():
                print(f"skip {name}: {cls.unavailable_reason()}", file=sys.stderr)
                continue
            for every in args.every:
                r = hmpnm.run(case, backend=name, coupling_every=every)
                s = r.summary
                h = r.history
                walls = h.loc[h["coupled"], "mechanics_wall_s"].to_numpy()
                steps = h.loc[h["coupled"], "mechanics_iterations"].to_numpy()
                n_grains = r.network.n_particles
                rows.append(
                    {
                        "backend": name,
                        "case": args.case,
                        "n": n,
                        "coupling_every": every,
                        "coupling_steps": s["coupling_steps"],
                        "first_step_s": float(walls[0]),
                        "warm_step_median_s": float(np.median(walls[1:]))
                        if len(walls) > 1
                        else float("nan"),
                        "warm_step_max_s": float(walls[1:].max())
                        if len(walls) > 1
                        else float("nan"),
                        "run_wall_s": s["wall_time_s"]["total"],
                        "dem_steps": int(steps.sum()),
                        "particle_steps_per_s": float(steps.sum() * n_grains / walls.sum()),
                        "max_displacement_m": s["max_displacement_m"],
                        "spring_every_event_max_displacement_m": ref["max_displacement_m"],
                        "max_u_rel_diff_vs_spring": s["max_displacement_m"]
                        / ref["max_displacement_m"]
                        - 1,
                        "saturation": s["saturation_at_breakthrough"],
                        "spring_saturation": ref["saturation_at_breakthrough"],
                        "rearranged": s["rearranged"],
                    }
                )
                print(rows[-1], flush=True)
    if not rows:
        print("no DEM backend available", file=sys.stderr)
        return 1
    write_rows(rows, args.out)
    print(
        f"{'backend':<9}{'n':>4}{'K':>4}{'steps':>6}{'first s':>9}{'warm s':>8}{'run s':>8}"
        f"{'max|u| mm':>10}{'spring mm':>10}"
    )
    for r in rows:
        print(
            f"{r['backend']:<9}{r['n']:>4}{r['coupling_every']:>4}{r['coupling_steps']:>6}"
            f"{r['first_step_s']:>9.3f}{r['warm_step_median_s']:>8.3f}{r['run_wall_s']:>8.1f}"
            f"{1e3 * r['max_displacement_m']:>10.4f}"
            f"{1e3 * r['spring_every_event_max_displacement_m']:>10.4f}"
        )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
