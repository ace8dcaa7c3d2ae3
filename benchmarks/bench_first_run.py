"""First use: `hmpnm run S17` in a fresh process with an empty numba cache, then warm.

Each run is a child process ``python -m hmpnm run S17 --out TMP --quiet --no-vtk
--no-figures`` with ``NUMBA_CACHE_DIR`` set to a new, empty folder (so nothing this
tree or an earlier run compiled is reused); the second child reuses that folder
(warm cache).  Prints a table and writes benchmarks/results/bench_first_run.csv:
wall time and the child's CPU time (user + system, which the other processes on a
shared machine inflate less than the wall time), and the cache files written.
With ``--profile`` also ``<out stem>_kernels.csv``: per kernel, exclusive compile s and
signatures compiled.

With ``--profile`` the children also record numba's compile events
(``numba.core.event``, "numba:compile") and the table lists the kernels whose
compilation took longest (exclusive of the callees compiled inside them) and how
many signatures each kernel was compiled for.

    python benchmarks/bench_first_run.py [--case S17] [--repeat 1] [--profile]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from _common import write_rows

ROOT = Path(__file__).resolve().parents[1]


def _child_profile(out_json: str, argv: list[str]) -> int:
    """Run the CLI in this process and write its compile events to ``out_json``."""
    from numba.core import event

    records: list[dict] = []

    class Listener(event.Listener):
        def __init__(self) -> None:
            self.stack: list[float] = []

        def on_start(self, ev) -> None:
            self.stack.append(time.perf_counter())

        def on_end(self, ev) -> None:
            t0 = self.stack.pop()
            data = ev.data or {}
            disp = data.get("dispatcher")
            fn = getattr(disp, "py_func", None)
            name = f"{fn.__module__}.{fn.__qualname__}" if fn else str(ev.kind)
            records.append(
                {
                    "name": name,
                    "args": str(data.get("args"))[:300],
                    "s": time.perf_counter() - t0,
                    "depth": len(self.stack),
                }
            )

    event.register("numba:compile", Listener())
    from hmpnm.cli import main

    try:
        rc = main(argv)
    finally:
        Path(out_json).write_text(json.dumps(records))
    return int(rc or 0)


def exclusive(records: list[dict]) -> dict[str, dict]:
    """Per kernel: compile time without the callees compiled inside it, signatures."""
    child = defaultdict(float)
    out: dict[str, dict] = defaultdict(lambda: {"s": 0.0, "signatures": 0})
    for r in records:  # events end callee first
        d = r["depth"]
        own = r["s"] - child.pop(d + 1, 0.0)
        child[d] += r["s"]
        out[r["name"]]["s"] += own
        out[r["name"]]["signatures"] += 1
    return dict(out)


def one_run(case: str, cache: Path, profile: bool) -> dict:
    out = Path(tempfile.mkdtemp(prefix="hmpnm-first-")) / "run"
    argv = ["run", case, "--out", str(out), "--quiet", "--no-vtk", "--no-figures"]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    prof = out.parent / "compile.json"
    if profile:
        cmd = [sys.executable, __file__, "--child", str(prof), "--", *argv]
    else:
        cmd = [sys.executable, "-m", "hmpnm", *argv]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    summary = json.loads((out / "summary.json").read_text())
    row = {
        "wall_s": wall,
        "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        "run_wall_s": summary["wall_time_s"]["total"],
        "cache_files": sum(1 for _ in cache.rglob("*.nb[ic]")),
        "events": summary["events"],
        "max_displacement_m": summary["max_displacement_m"],
    }
    if profile:
        row["compile"] = exclusive(json.loads(prof.read_text()))
    return row


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--child"]:
        return _child_profile(argv[1], argv[3:])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="S17")
    parser.add_argument("--repeat", type=int, default=1, help="cold/warm pairs")
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--label", default="", help="a name for this tree's state")
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_first_run.csv"
    )
    args = parser.parse_args(argv)
    rows, kernels = [], []
    for rep in range(args.repeat):
        cache = Path(tempfile.mkdtemp(prefix="hmpnm-numba-cache-"))
        for kind in ("cold", "warm"):
            load = os.getloadavg()[0]
            r = one_run(args.case, cache, args.profile)
            compile_ = r.pop("compile", None)
            rows.append({"label": args.label, "case": args.case, "rep": rep, "cache": kind,
                         **r, "load_avg_1min": load})  # fmt: skip
            if compile_:
                top = sorted(compile_.items(), key=lambda kv: -kv[1]["s"])
                kernels += [
                    {"label": args.label, "rep": rep, "cache": kind, "kernel": name,
                     "exclusive_s": v["s"], "signatures": v["signatures"]}
                    for name, v in top
                ]  # fmt: skip
                total = sum(v["s"] for v in compile_.values())
                print(f"{kind}: compile events {total:.1f} s, top kernels (exclusive s, sigs):")
                for name, v in top[:15]:
                    print(f"  {v['s']:6.2f}  x{v['signatures']}  {name}")
    write_rows(rows, args.out)
    if kernels:
        write_rows(kernels, args.out.with_name(args.out.stem + "_kernels.csv"))
    head = f"{'case':<5} {'cache':<5} {'wall s':>7} {'cpu s':>7} {'run s':>6} {'files':>5}"
    print(f"{head} {'load':>5}")
    for r in rows:
        print(
            f"{r['case']:<5} {r['cache']:<5} {r['wall_s']:>7.1f} {r['cpu_s']:>7.1f} "
            f"{r['run_wall_s']:>6.2f} {r['cache_files']:>5} {r['load_avg_1min']:>5.1f}"
        )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
