"""S17 on spring coupled at every event against its floor, one refactorization of the
pressure matrix per event, measured in the same process.

For each n (default 50): the coupled run (``hmpnm.run(case, backend="spring",
coupling_every=1)``, every
event, the case's moving pore volumes) best of ``--repeat-run`` runs, wall and CPU
(process) seconds; the floor as bench_factor_floor.py measures it: the run's events ×
the engine's own numeric refactorization (``DynamicDrainage._refactor``, best of
``--repeat``, warm), timed in this process between the runs; their ratio (goal, issue
23: wall ≤ 1.3 × floor at n = 50).  One more run, instrumented (a timer around each
call; not one of the timed runs), splits the run's wall time into the flow engine's
refactorizations, its steps (active-set solves and time advance), the rest of its
radius update (entry pressures, conductances: ``_set_geometry``), its pore-volume
update, the spring solve, the coupling loop's throat radii and pore volumes, and the
rest (the loop's forces and bookkeeping, the run's set-up and summary), in wall and in
CPU (thread) seconds, with the fastest and the median refactorization of the run.

With ``--baseline PATH`` (a source tree of another hmpnm, e.g. main's) each round
also runs this script there in a child process (``PYTHONPATH=PATH``), alternating
with this one, so both see the same load; rows are labelled by ``--label`` and
``baseline``.  The machine's 1-minute load average is recorded (2 cores shared):
under load, wall times grow and the best-of floor less so; CPU seconds are the
steadier column then.

    python benchmarks/bench_spring_every.py [--sizes 50] [--repeat 30] [--repeat-run 3]
        [--rounds 3] [--baseline /path/to/main/tree] [--label branch] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from _common import write_rows
from bench_factor_floor import timed_engine

import hmpnm
from hmpnm.backends import spring
from hmpnm.case import paper
from hmpnm.coupling import loop as coupling
from hmpnm.flow import dynamic, stepper

DATA = Path(__file__).resolve().parents[1] / "docs/data"
GOAL_RATIO = 1.3

#: Instrumented calls: (owner, attribute, column).
PARTS = (
    (dynamic.DynamicDrainage, "_refactor", "refactor_s"),
    (dynamic.DynamicDrainage, "step", "flow_step_s"),
    (dynamic.DynamicDrainage, "update_radii", "update_radii_s"),
    (stepper.Stepper, "update_pore_volumes", "update_pore_volumes_s"),
    (spring.SpringBackend, "solve", "spring_solve_s"),
)


#: The split's columns, in the order printed.
SPLIT = ("refactor_s", "flow_step_s", "geometry_s", "update_pore_volumes_s", "spring_solve_s",
         "radii_volumes_s", "coupling_rest_s", "instrumented_s")  # fmt: skip


def _case(n: int):
    return paper("S17").replace(**{"network.n": n})


RADII_VOLUMES = "radii_volumes_s"


def _timed_call(fn, acc: dict, cpu: dict):
    def call(*a, **k):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            return fn(*a, **k)
        finally:
            acc[RADII_VOLUMES] = acc.get(RADII_VOLUMES, 0.0) + time.perf_counter() - t0
            cpu[RADII_VOLUMES] = cpu.get(RADII_VOLUMES, 0.0) + time.thread_time() - c0

    return call


def _timed_factory(factory, acc: dict, cpu: dict):
    return lambda *a, **k: _timed_call(factory(*a, **k), acc, cpu)


def instrumented(case) -> dict[str, float]:
    """One run with a timer around each of PARTS: wall and CPU (thread) seconds per
    part and the rest, and the refactorizations' fastest and median call (ms)."""
    acc = {col: 0.0 for *_, col in PARTS}
    cpu = {col: 0.0 for *_, col in PARTS}
    calls: list[float] = []
    saved = []
    for owner, name, col in PARTS:
        fn = owner.__dict__[name]
        saved.append((owner, name, fn))

        def timed(*a, _fn=fn, _col=col, **k):
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                return _fn(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                acc[_col] += dt
                cpu[_col] += time.thread_time() - c0
                if _col == "refactor_s":
                    calls.append(dt)

        setattr(owner, name, timed)
    # The coupling loop's throat radii and pore volumes: the per-network rules it builds.
    for name in ("radius_rule", "volume_rule"):
        fn = coupling.__dict__[name]
        saved.append((coupling, name, fn))
        setattr(coupling, name, _timed_factory(fn, acc, cpu))
    try:
        t0, c0 = time.perf_counter(), time.thread_time()
        hmpnm.run(case, backend="spring", coupling_every=1)
        wall, wall_cpu = time.perf_counter() - t0, time.thread_time() - c0
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)
    out = {}
    for tag, d, total in (("", acc, wall), ("cpu_", cpu, wall_cpu)):
        d = dict(d)
        d["geometry_s"] = d.pop("update_radii_s") - d["refactor_s"]
        d["radii_volumes_s"] = d.pop(RADII_VOLUMES, 0.0)
        d["coupling_rest_s"] = total - sum(d.values())
        d["instrumented_s"] = total
        out.update({f"{tag}{k}": v for k, v in d.items()})
    out["refactor_in_run_min_ms"] = 1e3 * min(calls)
    out["refactor_in_run_median_ms"] = 1e3 * sorted(calls)[len(calls) // 2]
    return out


def measure(n: int, repeat: int, repeat_run: int) -> dict:
    """One round at size n: runs, floor and the instrumented split (seconds)."""
    case = _case(n)
    hmpnm.run(case, backend="spring", coupling_every=1)  # warm: kernels loaded, caches filled
    load0 = os.getloadavg()[0]
    walls, cpus, summary = [], [], None
    for _ in range(repeat_run):
        c0, t0 = time.process_time(), time.perf_counter()
        summary = hmpnm.run(case, backend="spring", coupling_every=1).summary
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    _, best, *_ = timed_engine(case, repeat)
    events = int(summary["events"])
    floor = events * best["refactor"]
    row = {
        "case": "S17", "n": n, "events": events,
        "factorizations": summary["solver"]["flow_factorizations"],
        "run_wall_s": min(walls), "run_cpu_s": min(cpus),
        "refactor_ms": 1e3 * best["refactor"], "solve_ms": 1e3 * best["solve"],
        "floor_s": floor, "ratio_wall": min(walls) / floor, "ratio_cpu": min(cpus) / floor,
        "goal_ratio": GOAL_RATIO,
        "saturation_at_breakthrough": summary["saturation_at_breakthrough"],
        "max_displacement_m": summary["max_displacement_m"],
    }  # fmt: skip
    row.update(instrumented(case))
    row["load_average_1min_start"] = load0
    row["load_average_1min_end"] = os.getloadavg()[0]
    row["measured_at"] = time.strftime("%Y-%m-%d %H:%M")
    return row


def _child(a: argparse.Namespace, n: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(a.baseline)}
    cmd = [sys.executable, __file__, "--child", "--sizes", str(n), "--repeat", str(a.repeat)]
    cmd += ["--repeat-run", str(a.repeat_run)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[50])
    ap.add_argument("--repeat", type=int, default=30, help="refactorizations timed (best of)")
    ap.add_argument("--repeat-run", type=int, default=3, help="coupled runs timed (best of)")
    ap.add_argument("--rounds", type=int, default=1, help="alternations with --baseline")
    ap.add_argument("--baseline", type=Path, help="another hmpnm source tree to run beside")
    ap.add_argument("--label", default="branch")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=DATA / "bench_spring_every.csv")
    a = ap.parse_args()
    if a.child:
        print(json.dumps(measure(a.sizes[0], a.repeat, a.repeat_run)))
        return
    rows = []
    for n in a.sizes:
        for rnd in range(a.rounds):
            runs = [(a.label, lambda n=n: measure(n, a.repeat, a.repeat_run))]
            if a.baseline is not None:
                runs.append(("baseline", lambda n=n: _child(a, n)))
            for label, fn in runs if rnd % 2 == 0 else runs[::-1]:
                r = {"label": label, "round": rnd, "hmpnm": "", **fn()}
                r["hmpnm"] = str(a.baseline) if label == "baseline" else hmpnm.__file__
                rows.append(r)
                print(
                    f"{label:<9} n = {n}  events {r['events']}  run wall {r['run_wall_s']:6.3f} s"
                    f"  cpu {r['run_cpu_s']:6.3f} s  floor {r['floor_s']:6.3f} s "
                    f"({r['refactor_ms']:.3f} ms)  ratio wall {r['ratio_wall']:5.2f} "
                    f"cpu {r['ratio_cpu']:5.2f} (goal {GOAL_RATIO})  load "
                    f"{r['load_average_1min_start']:.1f}->{r['load_average_1min_end']:.1f}"
                )
                for tag in ("", "cpu_"):
                    print(
                        f"          one instrumented run, {tag or 'wall_'}s: "
                        + "  ".join(f"{k[:-2]} {r[tag + k]:.3f}" for k in SPLIT)
                    )
                print(
                    f"          refactorizations in the run: fastest "
                    f"{r['refactor_in_run_min_ms']:.3f} ms, median "
                    f"{r['refactor_in_run_median_ms']:.3f} ms"
                )
    print(f"wrote {write_rows(rows, a.out)}")


if __name__ == "__main__":
    main()
