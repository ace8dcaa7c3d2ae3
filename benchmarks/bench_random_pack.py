"""What ``random_pack`` costs and how well it meets its tolerances (MODEL.md §12).

N = 400, 1 000, 2 500 (and 10 000 with ``--large``) grains, radii uniform in
[0.8a, 1.2a], a = 1 mm, σ' = 2.5 kPa, E* = 500 kPa (the paper's defaults), seeds 0–2;
and E* = 50 MPa (overlaps ~0.4 % of a) at N = 400, 1 000, 2 500, seed 0.  Per pack:
wall and CPU (process) time, iterations (L-BFGS + Newton), the largest relative
wall-stress error, the largest unbalanced force on a non-rattler over the mean
contact force, packing fraction, coordination (grain–grain, per non-rattler),
rattlers, the mean overlap over the mean radius, and the load average (the machine
is shared: CPU time is the steadier number).  The goal is ≤ 10 s for N = 2 500 at the
defaults.  Prints a table and writes docs/data/bench_random_pack.csv.

    python benchmarks/bench_random_pack.py [--large] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

from _common import write_rows

from hmpnm.packs.random import random_pack

OUT = Path(__file__).resolve().parent.parent / "docs" / "data" / "bench_random_pack.csv"
BASE = {"radius_min_m": 0.8e-3, "radius_max_m": 1.2e-3, "confining_stress_Pa": 2.5e3}
GOAL_S = 10.0  # N = 2 500 at the defaults


def one(n: int, e_star: float, seed: int) -> dict:
    """Make one pack and measure it."""
    t0, c0 = time.perf_counter(), time.process_time()
    p = random_pack(n_grains=n, effective_modulus_Pa=e_star, seed=seed, **BASE)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sigma = BASE["confining_stress_Pa"]
    return {
        "n_grains": n,
        "E_star_Pa": e_star,
        "seed": seed,
        "wall_s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "iterations": p.iterations,
        "newton_iterations": p.newton_iterations,
        "max_wall_stress_rel_err": max(abs(s / sigma - 1) for s in p.wall_stress_Pa.values()),
        "max_unbalanced_over_mean_force": p.max_unbalanced_N / p.mean_contact_force_N,
        "packing_fraction": round(p.packing_fraction, 5),
        "coordination": round(p.coordination, 4),
        "coordination_with_walls": round(p.coordination_with_walls, 4),
        "rattlers": int(p.rattlers.sum()),
        "mean_overlap_over_a": round(float(p.overlaps.mean() / p.radii.mean()), 5),
        "aspect_final": round(p.box[0] / p.box[1], 4),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "machine": f"{platform.machine()} {os.cpu_count()} cpu",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--large", action="store_true", help="also N = 10 000 at the defaults")
    ap.add_argument("--no-stiff", action="store_true", help="skip the E* = 50 MPa rows")
    args = ap.parse_args()
    random_pack(n_grains=20, effective_modulus_Pa=5e5, seed=0, **BASE)  # compile
    plan = [(n, 5e5, s) for n in (400, 1000, 2500) for s in args.seeds]
    if args.large:
        plan += [(10_000, 5e5, s) for s in args.seeds]
    if not args.no_stiff:
        plan += [(n, 5e7, 0) for n in (400, 1000, 2500)]
    rows = []
    cols = ("n_grains", "E_star_Pa", "seed", "wall_s", "cpu_s", "iterations",
            "max_wall_stress_rel_err", "max_unbalanced_over_mean_force", "packing_fraction",
            "coordination", "rattlers", "load_average_1min")  # fmt: skip
    print(" ".join(f"{c:>12.12}" for c in cols), flush=True)
    for n, e_star, seed in plan:
        rows.append(one(n, e_star, seed))
        print(" ".join(f"{rows[-1][c]:>12.4g}" for c in cols), flush=True)
    goal = [r["wall_s"] for r in rows if r["n_grains"] == 2500 and r["E_star_Pa"] == 5e5]
    if goal:
        print(f"N = 2 500 defaults: worst {max(goal):.2f} s wall (goal ≤ {GOAL_S:g} s)")
    print(f"wrote {write_rows(rows, OUT)}")


if __name__ == "__main__":
    main()
