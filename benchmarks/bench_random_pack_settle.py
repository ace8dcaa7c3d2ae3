"""A random pack of about 2 500 grains: made how fast, how close to σ', and does a
DEM engine started from it stay put?

Makes the pack of S17 at n = 49 ((n + 1)² = 2 500 grains, radii in [0.8a, 1.2a],
pack seeds 0–2), reports its making time, largest wall-stress error, packing
fraction and coordination, then builds it on YADE and LIGGGHTS and relaxes it
for 20 000 steps with no fluid force: the largest grain move over the smallest
radius.

    python benchmarks/bench_random_pack_settle.py [--seeds 0 1 2]
        [--out docs/data/bench_random_pack_settle.csv]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

import numpy as np
from _common import write_rows

from hmpnm.backends import get
from hmpnm.backends.base import pack_spec
from hmpnm.case import paper
from hmpnm.network import from_case

SETTLE_STEPS = 20000


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--n", type=int, default=49)
    ap.add_argument("--out", type=Path, default=Path("docs/data/bench_random_pack_settle.csv"))
    a = ap.parse_args(argv)
    from_case(paper("S17").replace(**{"network.pack": "random", "network.n": 6}))  # compile
    rows = []
    for seed in a.seeds:
        case = paper("S17").replace(
            **{"network.pack": "random", "network.n": a.n, "network.pack_seed": seed}
        )
        t0 = time.perf_counter()
        net = from_case(case)
        made = time.perf_counter() - t0
        info = net.pack.info
        sigma = case.grains.confining_stress_Pa
        err = max(abs(v / sigma - 1) for v in info["wall_stress_Pa"].values())
        spec = pack_spec(net, case)
        spec = dataclasses.replace(
            spec, dem=dataclasses.replace(spec.dem, settle_steps=SETTLE_STEPS)
        )
        r_min = float(spec.grain_radii.min())
        row = {
            "seed": seed, "grains": net.n_particles, "pores": net.n_pores,
            "network_s": made, "max_wall_stress_rel_err": err,
            "packing_fraction": info["packing_fraction"], "coordination": info["coordination"],
            "rattlers": info["rattlers"],
        }  # fmt: skip
        for engine in ("yade", "liggghts"):
            with get(engine)() as be:
                be.build(spec)
                be.apply_forces(np.zeros_like(spec.positions))
                s = be.solve()
                moved = float(np.hypot(*(be.positions() - spec.positions).T).max())
            row[f"{engine}_max_move_over_r_min"] = moved / r_min
            row[f"{engine}_steps"] = s.iterations
        row["load"] = os.getloadavg()[0]
        rows.append(row)
        print(row, flush=True)
    write_rows(rows, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
