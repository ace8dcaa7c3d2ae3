"""Growth with network size: coupled runs and quasi-static invasion percolation.

Coupled: paper case S17 on the spring backend, every-event coupling, at
n = 25, 50, 100, 200 (n² pores); wall time of ``hmpnm.run`` (warm numba cache:
one untimed n = 10 run first in the same child), the fitted exponent b of
wall ∝ pores^b, and the peak RSS of the child process that ran it (one child
per n, its own ``os.wait4`` rusage).

Quasi-static: invasion percolation with trapping on n = 1000 (10⁶ pores),
hmpnm against OpenPNM (the ``bench`` extra) in the same child process, warm,
best of ``--ip-repeat``, with whether both give the same invaded order and
trapped set; the child's peak RSS.

``--partial N:EVENTS`` stops the coupled run at size N after EVENTS events (a
run too long for the session): its row gives the wall time of those events, the
time per event, and an estimate of the whole run (time per event of those
events times the event count extrapolated from the full sizes' fit), marked
"estimate"; the exponent is fitted over the full runs only.

Prints a table and writes benchmarks/results/bench_growth.csv.

    python benchmarks/bench_growth.py [--sizes 25 50 100 200] [--partial 200:2000]
        [--ip-n 1000] [--no-openpnm]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from _common import best_of, write_rows

ROOT = Path(__file__).resolve().parents[1]


def child_coupled(n: int, case_id: str, max_events: int = 0) -> dict:
    import hmpnm
    from hmpnm.case import paper

    hmpnm.run(paper(case_id).replace(**{"network.n": 10}))  # compile / load kernels
    case = paper(case_id).replace(**{"network.n": n})
    t0 = time.perf_counter()
    res = hmpnm.run(case, max_events=max_events or None)
    wall = time.perf_counter() - t0
    s = res.summary
    return {
        "wall_s": wall,
        "events": s["events"],
        "breakthrough": s["breakthrough"],
        "flow_s": s["wall_time_s"]["flow"],
        "mechanics_s": s["wall_time_s"]["mechanics"],
        "max_displacement_m": s["max_displacement_m"],
        "saturation": s["saturation_at_breakthrough"],
    }


def child_ip(n: int, repeat: int, with_openpnm: bool) -> dict:
    from hmpnm import flow, network

    gamma = 0.045
    net = network.lattice(n, seed=0)
    t_ours, res = best_of(lambda: flow.invasion_percolation(net, gamma), repeat=repeat)
    row: dict = {"hmpnm_s": t_ours, "openpnm_s": "", "ratio": "", "same_order": ""}
    if with_openpnm:
        try:
            import openpnm as op
        except ImportError:
            return row
        from hmpnm.testing.openpnm import openpnm_invasion, openpnm_network

        entry = 2 * gamma / net.throat_radius
        pn = openpnm_network(op, net)
        t_op, (seq, trapped) = best_of(
            lambda: openpnm_invasion(op, net, entry, pn=pn), repeat=repeat, warmup=0
        )
        theirs = np.argsort(seq, kind="stable")
        theirs = theirs[~trapped[theirs]]
        row.update(
            openpnm_s=t_op,
            ratio=t_ours / t_op,
            same_order=bool(
                np.array_equal(theirs, res.order) and np.array_equal(trapped, res.trapped)
            ),
            openpnm_version=op.__version__,
        )
    return row


def in_child(args: list[str]) -> tuple[dict, float]:
    """Run this script's child mode; its JSON result and peak RSS (MiB)."""
    env = {**os.environ}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.Popen(
        [sys.executable, __file__, "--child", *args],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    if proc.returncode != 0:
        raise RuntimeError(f"child {args} failed ({proc.returncode}):\n{out}")
    return json.loads(out.strip().splitlines()[-1]), usage.ru_maxrss / 1024.0  # KiB on Linux


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        kind = argv[1]
        if kind == "coupled":
            r = child_coupled(int(argv[2]), argv[3], int(argv[4]))
        else:
            r = child_ip(int(argv[2]), int(argv[3]), argv[4] == "1")
        print(json.dumps(r))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="S17")
    parser.add_argument("--sizes", type=int, nargs="*", default=[25, 50, 100, 200])
    parser.add_argument("--partial", nargs="*", default=[], help="N:EVENTS, see above")
    parser.add_argument("--ip-n", type=int, default=1000, help="0: skip")
    parser.add_argument("--ip-repeat", type=int, default=3)
    parser.add_argument("--no-openpnm", action="store_true")
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_growth.csv"
    )
    args = parser.parse_args(argv)
    partial = {int(k): int(v) for k, v in (p.split(":") for p in args.partial)}
    rows = []
    for n in args.sizes:
        r, rss = in_child(["coupled", str(n), args.case, str(partial.get(n, 0))])
        rows.append({"benchmark": "coupled spring every-event", "case": args.case, "n": n,
                     "pores": n * n, **r, "us_per_event": 1e6 * r["wall_s"] / r["events"],
                     "partial": n in partial, "peak_rss_mib": rss})  # fmt: skip
        print(f"n={n}: {r['wall_s']:.2f} s, {r['events']} events, {rss:.0f} MiB", flush=True)
    full = [r for r in rows if not r["partial"]]
    if len(full) >= 2:
        x = np.log([r["pores"] for r in full])
        b = float(np.polyfit(x, np.log([r["wall_s"] for r in full]), 1)[0])
        be, ae = np.polyfit(x, np.log([r["events"] for r in full]), 1)
        for r in rows:
            r["fitted_exponent"] = b
            if r["partial"]:
                events = float(np.exp(ae + be * np.log(r["pores"])))
                r["estimate_events"] = round(events)
                r["estimate_wall_s"] = r["wall_s"] / r["events"] * events
                print(f"n={r['n']}: estimate {r['estimate_wall_s']:.0f} s for ~{events:.0f} events")
        print(f"wall ∝ pores^{b:.2f} (full runs), events ∝ pores^{be:.2f}")
    if args.ip_n:
        with_op = "0" if args.no_openpnm else "1"
        r, rss = in_child(["ip", str(args.ip_n), str(args.ip_repeat), with_op])
        rows.append({"benchmark": "invasion_percolation+trapping", "case": "lattice seed 0",
                     "n": args.ip_n, "pores": args.ip_n**2, **r, "peak_rss_mib": rss})  # fmt: skip
        print(f"IP n={args.ip_n}: {r}  peak RSS {rss:.0f} MiB", flush=True)
    write_rows(rows, args.out)
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
