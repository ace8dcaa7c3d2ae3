"""What pore volumes that follow the grains cost (docs/pore_volumes.md).

S17 and S16 at n = 50 on spring, every-event coupling, run with ``pore_volumes =
"fixed"`` (the baseline) and ``"moving"`` alternately in this one process, ``--repeat``
times each; the median wall and CPU (process) time of each and their ratios, with
the load average.
Also the per-call time of the volume map (``moving_pore_volumes``) at n = 50, with
the corner map and Vc(x0) kept, as the coupling keeps them.
Prints a table and writes docs/data/bench_pore_volumes.csv.

    python benchmarks/bench_pore_volumes.py [--repeat 3] [--cases S17 S16]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

from _common import best_of, write_rows

import hmpnm
from hmpnm import network
from hmpnm.case import paper
from hmpnm.physics.pore import (
    corner_map,
    lattice_cell_volume,
    mirrored_corners,
    moving_pore_volumes,
)

OUT = Path(__file__).resolve().parent.parent / "docs" / "data" / "bench_pore_volumes.csv"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cases", nargs="+", default=["S17", "S16"])
    args = ap.parse_args()
    hmpnm.run(paper("S17").replace(**{"network.n": 12}), backend="spring")  # compile
    rows = []
    for cid in args.cases:
        walls: dict[str, list[float]] = {"fixed": [], "moving": []}
        cpus: dict[str, list[float]] = {"fixed": [], "moving": []}
        for _ in range(args.repeat):
            for mode in ("fixed", "moving"):  # alternate: the machine's load drifts
                t0, c0 = time.perf_counter(), time.process_time()
                hmpnm.run(paper(cid), backend="spring", coupling_every=1, pore_volumes=mode)
                walls[mode].append(time.perf_counter() - t0)
                cpus[mode].append(time.process_time() - c0)
        f, m = statistics.median(walls["fixed"]), statistics.median(walls["moving"])
        fc, mc = statistics.median(cpus["fixed"]), statistics.median(cpus["moving"])
        rows.append(
            {
                "what": f"{cid} n=50 spring every event",
                "fixed_s": round(f, 3),
                "moving_s": round(m, 3),
                "ratio": round(m / f, 3),
                "fixed_cpu_s": round(fc, 3),
                "moving_cpu_s": round(mc, 3),
                "cpu_ratio": round(mc / fc, 3),
                "load_avg_1min": round(os.getloadavg()[0], 2),
            }
        )
        print(rows[-1], flush=True)
    net = network.from_case(paper("S17"))
    x0 = net.particle_coords
    x = x0 + 1e-5
    pp, mirrors, a = net.pore_particles, net.mirror_lines, net.grain_radius
    corners = corner_map(pp, mirrors)  # kept by the coupling, as Vc(x0)
    vc0 = lattice_cell_volume(mirrored_corners(x0, pp, mirrors), a)
    call, _ = best_of(
        lambda: moving_pore_volumes(
            x, x0, pp, net.pore_volume, net.pore_share, a, initial_cell_volume=vc0,
            corners=corners,
        ),
        repeat=20,
    )  # fmt: skip
    rows.append(
        {
            "what": "moving_pore_volumes, n=50 (one call, as the coupling makes it)",
            "moving_s": round(call, 6),
            "load_avg_1min": round(os.getloadavg()[0], 2),
        }
    )
    print(rows[-1])
    print(f"wrote {write_rows(rows, OUT)}")


if __name__ == "__main__":
    main()
