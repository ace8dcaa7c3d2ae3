"""First use: `hmpnm run S17` in a fresh process with an empty numba cache, then warm.

The run is on the default backend (contact, coupled every 25 filling events).

Each run is a child process running ``hmpnm run S17 --out TMP --quiet --no-vtk
--no-figures`` (the CLI's ``main`` inside this script, so that it can record CPU
marks) with ``NUMBA_CACHE_DIR`` set to a new, empty folder (so nothing this tree or
an earlier run compiled is reused); the second child reuses that folder (warm
cache).  ``--baseline DIR`` runs another checkout (main's) the same way, alternating
with this one.  Prints a table and writes benchmarks/results/bench_first_run.csv:
wall time, the CPU time (user + system) of the run and of the ahead-of-time compile
child it starts (hmpnm.jobs.precompile), which the other processes on a shared
machine inflate less than the wall time, and ``two_core_estimate_s``: the wall time
two idle cores would give, from the CPU marks (the parent's work and the child's
overlap until the parent waits for the child), the cache files written.

With ``--profile`` the children also record numba's compile events
(``numba.core.event``: "numba:compile", and "numba:llvm_lock" for the time in LLVM)
and ``<out stem>_kernels.csv`` lists, per kernel, the compile seconds exclusive of
the callees compiled inside it, of them the seconds in LLVM (optimization and
machine code; the rest is numba's front end: bytecode analysis, type inference,
lowering), and the signatures compiled.  Only the run's own process is profiled:
with ``HMPNM_COMPILE_AHEAD=0`` that is every kernel.

    python benchmarks/bench_first_run.py [--case S17] [--repeat 1] [--profile]
        [--label NAME] [--baseline /work/main] [--out CSV]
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


def _cpu(who: int = resource.RUSAGE_SELF) -> float:
    r = resource.getrusage(who)
    return r.ru_utime + r.ru_stime


def _timed_ahead(marks: dict) -> None:
    """Record this process's CPU seconds when it starts the ahead-of-time child and
    when it starts and ends waiting for it, and the child's CPU seconds."""
    try:
        from hmpnm.jobs import precompile
    except ImportError:  # a tree without it (the baseline)
        return
    start, wait, release = precompile.start, precompile.Ahead.wait, precompile.Ahead.release

    def timed_start(*a, **k):
        marks["cpu_at_spawn_s"] = _cpu()
        return start(*a, **k)

    def timed_wait(self) -> None:
        marks["cpu_at_wait_s"] = _cpu()
        wait(self)
        marks["cpu_after_wait_s"] = _cpu()
        marks["child_cpu_s"] = _cpu(resource.RUSAGE_CHILDREN)

    def timed_release(self) -> None:
        marks.setdefault("cpu_at_release_s", _cpu())  # its share compiled
        release(self)

    precompile.start, precompile.Ahead.wait = timed_start, timed_wait
    precompile.Ahead.release = timed_release


def _child(out_json: str, argv: list[str], profile: bool) -> int:
    """Run the CLI in this process; write its CPU marks and, with ``profile``, its
    compile events to ``out_json``."""
    from numba.core import event

    records: list[dict] = []
    marks: dict = {}
    _timed_ahead(marks)

    stack: list[list[float]] = []  # per open compile: start time, LLVM seconds inside it
    llvm = {"depth": 0, "t0": 0.0}

    class Compiles(event.Listener):
        def on_start(self, ev) -> None:
            stack.append([time.perf_counter(), 0.0])

        def on_end(self, ev) -> None:
            t0, llvm_s = stack.pop()
            data = ev.data or {}
            disp = data.get("dispatcher")
            fn = getattr(disp, "py_func", None)
            name = f"{fn.__module__}.{fn.__qualname__}" if fn else str(ev.kind)
            records.append(
                {
                    "name": name,
                    "args": str(data.get("args"))[:300],
                    "s": time.perf_counter() - t0,
                    "llvm_s": llvm_s,  # exclusive: nested compiles keep their own
                    "depth": len(stack),
                }
            )

    class Llvm(event.Listener):
        """Time under numba's LLVM lock (optimization and machine code), given to the
        innermost compile open at the time; the rest of a compile is numba's front end
        (bytecode analysis, type inference, lowering to LLVM IR)."""

        def on_start(self, ev) -> None:
            if llvm["depth"] == 0:
                llvm["t0"] = time.perf_counter()
            llvm["depth"] += 1

        def on_end(self, ev) -> None:
            llvm["depth"] -= 1
            if llvm["depth"] == 0 and stack:
                stack[-1][1] += time.perf_counter() - llvm["t0"]

    if profile:
        event.register("numba:compile", Compiles())
        event.register("numba:llvm_lock", Llvm())
    from hmpnm.cli import main

    try:
        rc = main(argv)
    finally:
        marks["cpu_total_s"] = _cpu()
        Path(out_json).write_text(json.dumps({"records": records, "marks": marks}))
    return int(rc or 0)


def two_core_estimate(m: dict) -> float:
    """Wall seconds on two idle cores, from the CPU marks: the parent's work and the
    child's (started at the parent's ``cpu_at_spawn_s``) overlap until the wait.  It
    leaves out any time the child idles waiting for the parent's share (released at
    the parent's ``cpu_at_release_s``)."""
    if "cpu_at_wait_s" not in m:  # no child: one process
        return m["cpu_total_s"]
    ready = max(m["cpu_at_wait_s"], m["cpu_at_spawn_s"] + m["child_cpu_s"])
    return ready + m["cpu_total_s"] - m["cpu_after_wait_s"]


def exclusive(records: list[dict]) -> dict[str, dict]:
    """Per kernel: compile time without the callees compiled inside it, signatures."""
    child = defaultdict(float)
    out: dict[str, dict] = defaultdict(lambda: {"s": 0.0, "llvm_s": 0.0, "signatures": 0})
    for r in records:  # events end callee first
        d = r["depth"]
        own = r["s"] - child.pop(d + 1, 0.0)
        child[d] += r["s"]
        out[r["name"]]["s"] += own
        out[r["name"]]["llvm_s"] += r.get("llvm_s", 0.0)
        out[r["name"]]["signatures"] += 1
    return dict(out)


def one_run(case: str, cache: Path, profile: bool, root: Path = ROOT) -> dict:
    out = Path(tempfile.mkdtemp(prefix="hmpnm-first-")) / "run"
    argv = ["run", case, "--out", str(out), "--quiet", "--no-vtk", "--no-figures"]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    env["PYTHONPATH"] = os.pathsep.join([str(root), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    prof = out.parent / "compile.json"
    flag = "--child-profile" if profile else "--child"
    cmd = [sys.executable, __file__, flag, str(prof), "--", *argv]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    # In the tree's folder: the ahead-of-time child (python -m hmpnm.jobs.precompile)
    # imports hmpnm from its working folder first, and must compile the tree's own kernels.
    proc = subprocess.run(cmd, env=env, cwd=root, capture_output=True, text=True)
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
    child = json.loads(prof.read_text())
    marks = child["marks"]
    row["child_cpu_s"] = marks.get("child_cpu_s", 0.0)
    row["cpu_at_spawn_s"] = marks.get("cpu_at_spawn_s", 0.0)
    row["cpu_at_release_s"] = marks.get("cpu_at_release_s", 0.0)  # the parent's share done
    row["cpu_at_wait_s"] = marks.get("cpu_at_wait_s", 0.0)  # the parent's, before waiting
    row["two_core_estimate_s"] = two_core_estimate(marks)
    if profile:
        row["compile"] = exclusive(child["records"])
    return row


def _report(compile_: dict, label: str, rep: int, kind: str) -> list[dict]:
    """Print the kernels whose compile took longest; their rows for the kernels CSV."""
    top = sorted(compile_.items(), key=lambda kv: -kv[1]["s"])
    total = sum(v["s"] for v in compile_.values())
    total_llvm = sum(v["llvm_s"] for v in compile_.values())
    print(
        f"{label} {kind}: compile events {total:.1f} s ({total_llvm:.1f} s in LLVM), "
        "top kernels (exclusive s, of it LLVM s, signatures):"
    )
    for name, v in top[:15]:
        print(f"  {v['s']:6.2f} {v['llvm_s']:6.2f}  x{v['signatures']}  {name}")
    return [
        {"label": label, "rep": rep, "cache": kind, "kernel": name, "exclusive_s": v["s"],
         "llvm_s": v["llvm_s"], "signatures": v["signatures"]}
        for name, v in top
    ]  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] in (["--child"], ["--child-profile"]):
        return _child(argv[1], argv[3:], profile=argv[0] == "--child-profile")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", default="S17")
    parser.add_argument("--repeat", type=int, default=1, help="cold/warm pairs")
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--label", default="", help="a name for this tree's state")
    parser.add_argument(
        "--baseline",
        type=Path,
        help="another checkout (e.g. main's) run alternately with this one, label 'baseline'",
    )
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_first_run.csv"
    )
    args = parser.parse_args(argv)
    rows, kernels = [], []
    trees = [("baseline", args.baseline.resolve())] if args.baseline else []
    trees.append((args.label, ROOT))
    for rep in range(args.repeat):
        for label, root in trees:
            cache = Path(tempfile.mkdtemp(prefix="hmpnm-numba-cache-"))
            for kind in ("cold", "warm"):
                load = os.getloadavg()[0]
                r = one_run(args.case, cache, args.profile, root)
                compile_ = r.pop("compile", None)
                rows.append({"label": label, "case": args.case, "rep": rep, "cache": kind,
                             **r, "load_avg_1min": load})  # fmt: skip
                if compile_:
                    kernels += _report(compile_, label, rep, kind)
    write_rows(rows, args.out)
    if kernels:
        write_rows(kernels, args.out.with_name(args.out.stem + "_kernels.csv"))
    head = f"{'tree':<14} {'case':<5} {'cache':<5} {'wall s':>7} {'cpu s':>7} {'child':>6}"
    print(f"{head} {'2-core':>6} {'run s':>6} {'files':>5} {'load':>5}")
    for r in rows:
        print(
            f"{r['label'][:14]:<14} {r['case']:<5} {r['cache']:<5} {r['wall_s']:>7.1f} "
            f"{r['cpu_s']:>7.1f} {r['child_cpu_s']:>6.1f} {r['two_core_estimate_s']:>6.1f} "
            f"{r['run_wall_s']:>6.2f} {r['cache_files']:>5} {r['load_avg_1min']:>5.1f}"
        )
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
