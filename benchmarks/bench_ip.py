"""Quasi-static invasion percolation with trapping: hmpnm against OpenPNM 3.6 and
against hmpnm's former kernels, on the seeded n × n lattice (seed 0, λ = 0.3).

Timed regions (the network and its entry pressures 2γ/r are built before):

- hmpnm: ``flow.invasion_percolation(net, entry=entry)`` — NaN check, radix sort
  of the entry pressures, incidence rows, the invasion, reverse union–find
  trapping, the result (pore steps, order, pressures, breakthrough, saturation).
- OpenPNM: ``hmpnm.studies.openpnm.openpnm_invasion`` on a prebuilt OpenPNM
  network — Phase and InvasionPercolation objects, argsort of the entries, its
  incidence matrix, its heap run, outlets, apply_trapping (adjacency matrix,
  trapping, throat masks).
- former: ``hmpnm.testing.invasion.reference_invasion`` (the heapq kernels of
  before), on ``Network.adjacency`` cached by its untimed warm-up call.

All three run warm in one child process per n, in rotating order, best of
``--repeat`` (wall and CPU seconds).  Peak RSS: one fresh child per (n, code)
that builds the network and runs that code once (``os.wait4`` rusage);
``network`` is the network alone.  Compile: a child with an empty
NUMBA_CACHE_DIR times the first and second call of each hmpnm path on n = 10.

Prints a table and writes docs/data/bench_ip.csv.

    python benchmarks/bench_ip.py [--sizes 100 400 1000] [--repeat 5] [--no-openpnm]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import write_rows

ROOT = Path(__file__).resolve().parents[1]
GAMMA = 0.045


def _setup(n: int):
    from hmpnm import network

    net = network.lattice(n, seed=0)
    return net, 2 * GAMMA / net.throat_radius


def _codes(net, entry, with_openpnm: bool) -> dict:
    from hmpnm import flow
    from hmpnm.testing.invasion import reference_invasion

    codes = {
        "hmpnm": lambda: flow.invasion_percolation(net, entry=entry),
        "former": lambda: reference_invasion(net, entry),
    }
    if with_openpnm:
        import openpnm as op

        from hmpnm.studies.openpnm import openpnm_invasion, openpnm_network

        pn = openpnm_network(op, net)
        codes["openpnm"] = lambda: openpnm_invasion(op, net, entry, pn=pn)
    return codes


def child_time(n: int, repeat: int, with_openpnm: bool) -> dict:
    net, entry = _setup(n)
    codes = _codes(net, entry, with_openpnm)
    out = {name: fn() for name, fn in codes.items()}  # warm-up: caches, adjacency
    wall = {k: [] for k in codes}
    cpu = {k: [] for k in codes}
    names = list(codes)
    for rep in range(repeat):
        for name in names[rep % len(names) :] + names[: rep % len(names)]:
            w, c = time.perf_counter(), time.process_time()
            out[name] = codes[name]()
            wall[name].append(time.perf_counter() - w)
            cpu[name].append(time.process_time() - c)
    ours, former = out["hmpnm"], out["former"]
    row = {
        "hmpnm_s": min(wall["hmpnm"]),
        "hmpnm_cpu_s": min(cpu["hmpnm"]),
        "former_s": min(wall["former"]),
        "former_cpu_s": min(cpu["former"]),
        "ratio_hmpnm_over_former": min(wall["hmpnm"]) / min(wall["former"]),
        "same_as_former": bool(
            np.array_equal(ours.order, former.order)
            and np.array_equal(ours.trapped, former.trapped)
            and np.array_equal(ours.entry_pressure, former.entry_pressure)
        ),
        "trapped_pores": int(ours.trapped.sum()),
    }
    if with_openpnm:
        import openpnm as op

        seq, trapped = out["openpnm"]
        theirs = np.argsort(seq, kind="stable")
        theirs = theirs[~trapped[theirs]]
        row.update(
            openpnm_s=min(wall["openpnm"]),
            openpnm_cpu_s=min(cpu["openpnm"]),
            ratio_hmpnm_over_openpnm=min(wall["hmpnm"]) / min(wall["openpnm"]),
            ratio_cpu=min(cpu["hmpnm"]) / min(cpu["openpnm"]),
            same_as_openpnm=bool(
                np.array_equal(theirs, ours.order) and np.array_equal(trapped, ours.trapped)
            ),
            openpnm_version=op.__version__,
        )
    return row


def child_rss(n: int, code: str) -> dict:
    net, entry = _setup(n)
    if code != "network":
        _codes(net, entry, code == "openpnm")[code]()
    return {}


def child_compile() -> dict:
    net, entry = _setup(10)
    row = {}
    for name, fn in _codes(net, entry, False).items():
        t = []
        for _ in range(2):
            t0 = time.perf_counter()
            fn()
            t.append(time.perf_counter() - t0)
        row[f"{name}_first_call_s"] = t[0]
        row[f"{name}_compile_s"] = t[0] - t[1]
    return row


def in_child(args: list[str], env_extra: dict | None = None) -> tuple[dict, float]:
    """Run this script's child mode; its JSON result and peak RSS (MiB)."""
    env = {**os.environ, **(env_extra or {})}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.Popen(
        [sys.executable, __file__, "--child", *args], env=env, stdout=subprocess.PIPE, text=True
    )
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise RuntimeError(f"child {args} failed:\n{out}")
    return json.loads(out.strip().splitlines()[-1]), usage.ru_maxrss / 1024.0  # KiB on Linux


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        kind = argv[1]
        if kind == "time":
            r = child_time(int(argv[2]), int(argv[3]), argv[4] == "1")
        elif kind == "rss":
            r = child_rss(int(argv[2]), argv[3])
        else:
            r = child_compile()
        print(json.dumps(r))
        return 0
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 400, 1000])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--no-openpnm", action="store_true")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "data" / "bench_ip.csv")
    args = parser.parse_args(argv)
    try:
        import openpnm  # noqa: F401

        with_op = not args.no_openpnm
    except ImportError:
        with_op = False
    t0 = time.perf_counter()
    rows = []
    for n in args.sizes:
        load0 = os.getloadavg()[0]
        r, _ = in_child(["time", str(n), str(args.repeat), "1" if with_op else "0"])
        row = {"benchmark": "invasion_percolation+trapping", "n": n, "pores": n * n, **r}
        for code in ["network", "hmpnm", "former"] + (["openpnm"] if with_op else []):
            row[f"peak_rss_{code}_mib"] = in_child(["rss", str(n), code])[1]
        row["load_avg_1min"] = (load0 + os.getloadavg()[0]) / 2
        rows.append(row)
        print(
            f"n={n}: hmpnm {r['hmpnm_s']:.3f} s (cpu {r['hmpnm_cpu_s']:.3f})  "
            f"former {r['former_s']:.3f} s  "
            + (
                f"OpenPNM {r['openpnm_s']:.3f} s (cpu {r['openpnm_cpu_s']:.3f})  "
                f"ratio {r['ratio_hmpnm_over_openpnm']:.3f} (cpu {r['ratio_cpu']:.3f})  "
                f"same as OpenPNM {r['same_as_openpnm']}  "
                if with_op
                else ""
            )
            + f"same as former {r['same_as_former']}  "
            f"RSS hmpnm {row['peak_rss_hmpnm_mib']:.0f} MiB "
            f"(network alone {row['peak_rss_network_mib']:.0f})  load {row['load_avg_1min']:.1f}",
            flush=True,
        )
    with tempfile.TemporaryDirectory() as cache:
        c, _ = in_child(["compile"], {"NUMBA_CACHE_DIR": cache})
    rows.append({"benchmark": "first call, empty NUMBA_CACHE_DIR (n = 10)", **c})
    print("compile: " + "  ".join(f"{k}={v:.2f}" for k, v in c.items()), flush=True)
    write_rows(rows, args.out)
    print(f"wrote {args.out} ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
