"""The floor an exact every-event coupled run cannot go below: one refactorization
of the pressure matrix per coupled event.

Part ``factor``, for S17 at each n, on the matrix the flow engine factorizes (its
state after construction, rebuilt from the engine's conductances, ground terms and
inlet stabilizer, and checked against its factor to 1e-10): the engine's own
numeric refactorization (``DynamicDrainage._refactor``, the supernodal Cholesky the
coupled run calls after every mechanics solve) and one solve with that factor
(timed inside compiled code, as the engine calls it); SciPy's SuperLU factor + solve
of the network's Laplacian (the unit of bench_run.py); if scikit-sparse imports,
CHOLMOD's numeric refactorization (simplicial, supernodal) and solve of the same
matrix, and its rank-k update + downdate changing every throat conductance by a
random relative ±1e-5 (k = the throats) against refactorizing.  Events of a coupled
S17 run at that size: bench_growth's measured counts where given (n ≤ 100), else the
events of the case's flow alone (rigid backend, run here: 455 / 1790 / 7001 at
n = 25 / 50 / 100, within 1 % of the coupled counts).
``floor_s`` = events × our refactorization; ``solve_floor_s`` = events × one solve
(the floor even with no refactorization at all).  Goals (issue 14): n = 50 every
event ≤ 1.0 s, n = 200 ≤ 60 s.  All times best of ``--repeat``, warm, ours and
CHOLMOD's in alternation (the CHOLMOD update alternating with a refactorization;
best of 2 once one takes over 2 s).

Part ``reproduce``: the spring study of ``hmpnm reproduce`` (S1–S50, n = 50, every
event) and the contact runs beside it (every 25 events), each run as a sweep with
``--workers`` processes (2, as reproduce on this machine) into a scratch folder;
each case's numeric factorizations and events are read from its summary.json, and
one refactorization and one solve are timed at that case's network.  Per study:
Σ factorizations × refactorization / workers (and no less than the largest case) is
the floor of that sweep from refactorizations alone; goal: reproduce ≤ 30 s.

    python benchmarks/bench_factor_floor.py [--parts factor reproduce]
        [--sizes 25 50 100 200] [--repeat 20] [--workers 2] [--out PATH]
    (committed: --parts factor reproduce --repeat 30)
        [--out-reproduce PATH] [--sweep-dir DIR] [--cases S1 S2 ...]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np
from _common import write_rows
from _floor_common import (
    cholmod,
    cholmod_timers,
    cholmod_update,
    engine_matrix,
    our_solve,
    round_robin,
    sweep_counts,
    timed,
)
from bench_run import superlu_unit

import hmpnm
from hmpnm import network
from hmpnm.case import paper, paper_ids
from hmpnm.jobs.run import make_engine
from hmpnm.jobs.sweep import sweep
from hmpnm.studies.reproduce import BESIDE_EVERY

#: Events of S17 (spring, every event) measured by bench_growth.py (docs/data/bench_growth.csv).
MEASURED_EVENTS = {25: 452, 50: 1768, 100: 6931}
GOALS_S = {50: 1.0, 200: 60.0}
REPRODUCE_GOAL_S = 30.0
DATA = Path(__file__).resolve().parents[1] / "docs/data"


def _rhs(net) -> np.ndarray:
    """A seeded right-hand side touching every free pore (zero at the outlets)."""
    b = np.random.default_rng(1).standard_normal(net.n_pores)
    b[net.outlets] = 0.0
    return b


def timed_engine(case, repeat: int, extra=None):
    """The case's flow engine, the rhs, our solution and the residual of the rebuilt
    matrix, and the best seconds of our refactorization and solve and of the timers
    ``extra(engine, b, x)`` returns (with its columns), all in alternation."""
    net = network.from_case(case)
    engine = make_engine(case, net)
    b = _rhs(net)
    solve, x = our_solve(engine, b)
    a = engine_matrix(engine)
    resid = float(np.linalg.norm(a @ x - b) / np.linalg.norm(b))
    if resid > 1e-10:  # the rebuilt matrix is not the one the engine factorized
        raise RuntimeError(f"engine_matrix residual {resid:.1e} > 1e-10")
    timers, cols = extra(engine, b, x) if extra else ({}, {})
    best = round_robin({"refactor": timed(engine._refactor), "solve": solve, **timers}, repeat)
    return engine, best, cols, b, resid


def factor_part(a: argparse.Namespace) -> None:
    analyze = cholmod()
    extra = (lambda e, b, x: cholmod_timers(analyze, e, b, x)) if analyze else None
    rows = []
    for n in a.sizes:
        case = paper("S17").replace(**{"network.n": n})
        engine, best, cols, b, resid = timed_engine(case, a.repeat, extra)
        net = engine.network
        unit = superlu_unit(case)
        t0 = time.perf_counter()
        rigid = hmpnm.run(case, backend="rigid").summary  # flow alone: its events
        rigid_s = time.perf_counter() - t0
        events = MEASURED_EVENTS.get(n, rigid["events"])
        floor = events * best["refactor"]
        r = {
            "case": "S17",
            "n": n,
            "pores": net.n_pores,
            "throats": net.n_throats,
            "refactor_ms": 1e3 * best["refactor"],
            "solve_ms": 1e3 * best["solve"],
            "nnz_L": int(engine._fac.li.size),
            "engine_matrix_residual": resid,
            "superlu_unit_ms": 1e3 * unit,
            "events": events,
            "events_source": "spring run (bench_growth)" if n in MEASURED_EVENTS else "rigid run",
            "rigid_events": rigid["events"],
            "rigid_factorizations": rigid["solver"]["flow_factorizations"],
            "rigid_wall_s": rigid_s,  # one run
            "floor_s": floor,
            "solve_floor_s": events * best["solve"],
            "goal_s": GOALS_S.get(n, ""),
            "floor_over_goal": floor / GOALS_S[n] if n in GOALS_S else "",
        }
        if analyze is not None:
            r.update({f"{k}_ms": 1e3 * v for k, v in best.items() if k.startswith("cholmod")})
            r.update(cols)
            r.update(cholmod_update(analyze, engine, b, a.repeat))
            fastest = min(best["cholmod_simplicial_refactor"], best["cholmod_supernodal_refactor"])
            r["cholmod_floor_s"] = events * fastest
            for k in ("simplicial_refactor", "supernodal_refactor", "simplicial_solve"):
                ours = best["refactor" if k.endswith("refactor") else "solve"]
                r[f"cholmod_{k}_over_ours"] = best[f"cholmod_{k}"] / ours
            r["cholmod_solve_floor_s"] = events * best["cholmod_simplicial_solve"]
        r["load_average_1min"] = os.getloadavg()[0]
        r["measured_at"] = time.strftime("%Y-%m-%d %H:%M")
        rows.append(r)
        print(
            f"n = {n:>3}  pores {r['pores']:>6}  refactor {r['refactor_ms']:8.3f} ms  "
            f"solve {r['solve_ms']:7.3f} ms  SuperLU {r['superlu_unit_ms']:8.3f} ms  "
            f"events {events:>6}  floor {floor:8.2f} s  solve floor "
            f"{r['solve_floor_s']:7.2f} s  goal {r['goal_s']}"
        )
        if analyze is not None:
            print(
                f"         CHOLMOD refactor simplicial {r['cholmod_simplicial_refactor_ms']:8.3f}"
                f" / supernodal {r['cholmod_supernodal_refactor_ms']:8.3f} ms  solve "
                f"{r['cholmod_simplicial_solve_ms']:7.3f} / "
                f"{r['cholmod_supernodal_solve_ms']:7.3f} ms  update of all "
                f"{r['cholmod_update_all_rank']} throats {r['cholmod_update_all_ms']:9.2f} ms"
                f" ({r['cholmod_update_all_over_refactor']:.0f}x a refactor; break-even rank"
                f" {r['cholmod_update_breakeven_rank']:.0f})  floor {r['cholmod_floor_s']:.2f} s"
            )
    print(f"wrote {write_rows(rows, a.out)}")


def reproduce_part(a: argparse.Namespace) -> None:
    cases = [paper(i) for i in (a.cases or paper_ids())]
    scratch = a.sweep_dir or Path(tempfile.mkdtemp(prefix="bench_reproduce_floor_"))
    studies = (("spring", {}), ("contact", {"backend": "contact", "coupling_every": BESIDE_EVERY}))
    per_case = {}
    for c in cases:  # one refactorization and solve at each case's network (n = 50)
        engine, best, *_ = timed_engine(c, a.repeat)
        per_case[c.case_id] = (best["refactor"], best["solve"], int(engine._fac.li.size))
    rows = []
    for study, opts in studies:
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        res = sweep(cases, scratch / study, workers=a.workers, **opts)
        wall = time.perf_counter() - t0
        counts = sweep_counts(scratch / study)
        part = []
        for c in cases:
            k = counts[c.case_id]
            t_factor, t_solve, nnz = per_case[c.case_id]
            part.append({
                "study": study, "case": c.case_id, "n": c.network.n,
                "coupling_every": opts.get("coupling_every", 1), **k,
                "nnz_L": nnz, "refactor_ms": 1e3 * t_factor, "solve_ms": 1e3 * t_solve,
                "refactor_floor_s": k["factorizations"] * t_factor,
                "solve_floor_s": k["events"] * t_solve,
            })  # fmt: skip
        total = {
            key: sum(r[key] for r in part)
            for key in ("events", "coupling_steps", "factorizations", "run_wall_s", "run_flow_s",
                        "run_mechanics_s", "refactor_floor_s", "solve_floor_s")
        }  # fmt: skip
        floor = max(total["refactor_floor_s"] / a.workers, max(r["refactor_floor_s"] for r in part))
        part.append({
            "study": study, "case": "total", "n": 50,
            "coupling_every": opts.get("coupling_every", 1), **total,
            "workers": a.workers,
            "refactor_floor_per_worker_s": total["refactor_floor_s"] / a.workers,
            "sweep_floor_s": floor,
            "solve_floor_per_worker_s": total["solve_floor_s"] / a.workers,
            "sweep_wall_s": wall, "failed": res.failed, "goal_s": REPRODUCE_GOAL_S,
            "load_average_1min_start": load0, "load_average_1min_end": os.getloadavg()[0],
            "measured_at": time.strftime("%Y-%m-%d %H:%M"),
        })  # fmt: skip
        rows += part
        med = float(np.median([r["refactor_ms"] for r in part[:-1]]))
        print(
            f"{study:<8} (every {opts.get('coupling_every', 1)}): {total['events']} events, "
            f"{total['factorizations']} factorizations × ~{med:.3f} ms = "
            f"{total['refactor_floor_s']:.2f} s / {a.workers} workers = {floor:.2f} s floor "
            f"(solves alone {total['solve_floor_s'] / a.workers:.2f} s); sweep measured "
            f"{wall:.1f} s (runs' own {total['run_wall_s']:.1f} s, {res.failed} failed); "
            f"load {load0:.2f}->{os.getloadavg()[0]:.2f}; reproduce goal {REPRODUCE_GOAL_S} s"
        )
    print(f"sweeps in {scratch}")
    print(f"wrote {write_rows(rows, a.out_reproduce)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--parts", nargs="+", choices=["factor", "reproduce"], default=["factor"])
    ap.add_argument("--sizes", type=int, nargs="+", default=[25, 50, 100, 200])
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2, help="reproduce part")
    ap.add_argument("--cases", nargs="+", help="reproduce part (default: S1-S50)")
    ap.add_argument("--sweep-dir", type=Path, help="reproduce part (default: a new temp folder)")
    ap.add_argument("--out", type=Path, default=DATA / "bench_factor_floor.csv")
    ap.add_argument("--out-reproduce", type=Path, default=DATA / "bench_reproduce_floor.csv")
    a = ap.parse_args()
    if "factor" in a.parts:
        factor_part(a)
    if "reproduce" in a.parts:
        reproduce_part(a)


if __name__ == "__main__":
    main()
