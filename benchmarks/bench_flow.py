"""Flow-engine speed: invasion percolation against OpenPNM, and the dynamic engine.

Prints a table and writes benchmarks/results/bench_flow.csv.  Both codes run
warm in this process (one untimed call first), best of 3.  OpenPNM is the
``bench`` extra; without it its columns are empty.

    python benchmarks/bench_flow.py [--sizes 50 100 200 400] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from _common import best_of, write_rows

from hmpnm import flow, network
from hmpnm.case import paper
from hmpnm.jobs.run import drainage_inputs
from hmpnm.studies.openpnm import openpnm_invasion, openpnm_network
from hmpnm.testing import ReferenceDrainage

GAMMA = 0.045


def bench_ip(sizes: list[int]) -> list[dict]:
    try:
        import openpnm as op

        op_version = op.__version__
    except ImportError:
        op, op_version = None, ""
    rows = []
    for n in sizes:
        net = network.lattice(n, seed=0)
        entry = 2 * GAMMA / net.throat_radius
        t_ours, res = best_of(lambda net=net: flow.invasion_percolation(net, GAMMA))
        row = {
            "benchmark": "invasion_percolation+trapping",
            "case": f"n={n}",
            "pores": net.n_pores,
            "hmpnm_s": t_ours,
            "openpnm_s": "",
            "ratio_hmpnm_over_openpnm": "",
            "same_order": "",
            "openpnm_version": op_version,
        }
        if op is not None:
            pn = openpnm_network(op, net)
            t_op, (seq, trapped) = best_of(
                lambda net=net, pn=pn, entry=entry: openpnm_invasion(op, net, entry, pn=pn)
            )
            theirs = np.argsort(seq, kind="stable")
            theirs = theirs[~trapped[theirs]]
            row["openpnm_s"] = t_op
            row["ratio_hmpnm_over_openpnm"] = t_ours / t_op
            row["same_order"] = bool(
                np.array_equal(theirs, res.order) and np.array_equal(trapped, res.trapped)
            )
        rows.append(row)
    return rows


def bench_dynamic(case_ids: list[str]) -> list[dict]:
    rows = []
    for cid in case_ids:
        case = paper(cid)
        net = network.from_case(case)

        def run(net=net, case=case):
            eng = flow.DynamicDrainage(net, **drainage_inputs(case))
            events = eng.run()
            return eng, events

        t, (eng, events) = best_of(run)

        def run_reference(net=net, case=case):
            eng = ReferenceDrainage(net, **drainage_inputs(case), solver="direct")
            return eng.run()

        # The baseline: the obvious engine, one sparse factorization per solve.
        t_ref, ref_events = best_of(run_reference, repeat=1, warmup=0)
        rows.append(
            {
                "benchmark": "reference_to_breakthrough(rigid, refactorize every solve)",
                "case": f"{cid} n={case.network.n}",
                "pores": net.n_pores,
                "hmpnm_s": t_ref,
                "events": len(ref_events),
                "us_per_event": 1e6 * t_ref / len(ref_events),
                "saturation": ref_events[-1].saturation,
                "speedup_compiled": t_ref / t,
            }
        )
        rows.append(
            {
                "benchmark": "dynamic_to_breakthrough(rigid)",
                "case": f"{cid} n={case.network.n}",
                "pores": net.n_pores,
                "hmpnm_s": t,
                "events": len(events),
                "us_per_event": 1e6 * t / len(events),
                "saturation": events[-1].saturation,
                "factorizations": eng.factorizations,
                "active_set_iterations": eng.total_iterations,
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[50, 100, 200, 400])
    parser.add_argument("--cases", nargs="+", default=["S7", "S8"])
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_flow.csv"
    )
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    rows = bench_ip(args.sizes) + bench_dynamic(args.cases)
    write_rows(rows, args.out)
    for r in rows:
        cells = []
        for k, v in r.items():
            if isinstance(v, float):
                v = f"{v:.4g}"
            if v != "":
                cells.append(f"{k}={v}")
        print("  ".join(cells))
    print(f"wrote {args.out} ({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
