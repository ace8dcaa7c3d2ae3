"""Helpers of bench_factor_floor.py: the engine's own pressure matrix, its solve
timed inside compiled code, CHOLMOD (scikit-sparse) beside it, and the refactorization
counts of the reproduce study's sweeps.

Times are seconds (best of the given repeats, warm).  Without scikit-sparse the
CHOLMOD functions are not called (:func:`cholmod` returns None)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from numba import njit

from hmpnm import network
from hmpnm.flow._cholesky import solve_into


def cholmod():
    """scikit-sparse's ``analyze``, or None (with the reason printed) if not importable."""
    try:
        from sksparse.cholmod import analyze
    except ImportError as err:
        print(f"note: scikit-sparse not importable ({err}); CHOLMOD columns skipped")
        return None
    return analyze


def engine_matrix(engine) -> sp.csc_matrix:
    """The matrix ``_core.factor`` factorizes from the engine's current state (SI,
    m³/(s·Pa)): the Laplacian of the throat conductances now (g_now; 0 for a closed
    meniscus, kept as an explicit zero so the pattern is the engine's), identity rows
    at the outlets, the pores' ground terms plus the inlet stabilizer on the diagonal."""
    net = engine.network
    return network.laplacian(
        net.throat_conns, engine._st.g_now, net.n_pores, net.outlets, _ground(engine)
    )


@njit(cache=False)
def _solves(lp, li, lx, perm, iperm, b, work, out, k):  # pragma: no cover - compiled
    for _ in range(k):
        solve_into(lp, li, lx, perm, iperm, b, work, out)


def our_solve(engine, b: np.ndarray) -> tuple[Callable[[], float], np.ndarray]:
    """A timer of one forward/backward solve with the engine's current factor, called
    from compiled code as the engine calls it (seconds per solve, a batch of 10), and
    the solution."""
    f = engine._fac
    out, work = np.empty(b.size), np.empty(b.size)
    args = (f.lp, f.li, f.lx, f.perm, f.iperm, b, work, out)
    _solves(*args, 1)

    def timer(batch: int = 10) -> float:
        _solves(*args, 1)
        t0 = time.perf_counter()
        _solves(*args, batch)
        return (time.perf_counter() - t0) / batch

    return timer, out.copy()


def timed(fn: Callable[[], Any], batch: int = 1) -> Callable[[], float]:
    """A timer of ``fn()``: one untimed call (the caches warm), then seconds per call
    of ``batch`` calls in a row."""

    def call() -> float:
        fn()
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        return (time.perf_counter() - t0) / batch

    return call


def round_robin(timers: dict[str, Callable[[], float]], repeat: int) -> dict[str, float]:
    """Best seconds of each timer over ``repeat`` rounds, the timers alternating within
    a round (so load that comes and goes falls on all of them; each timer warms its
    own caches first, so the times are warm ones); two warm-up rounds."""
    for _ in range(2):
        for t in timers.values():
            t()
    best = dict.fromkeys(timers, float("inf"))
    for _ in range(repeat):
        for name, t in timers.items():
            best[name] = min(best[name], t())
    return best


def _update_columns(net, dg: np.ndarray, mask: np.ndarray) -> sp.csc_matrix:
    """C with C Cᵀ = Σ_t |dg_t| (e_i − e_j)(e_i − e_j)ᵀ over throats ``mask`` (an outlet
    end's row dropped: its row of the matrix is held)."""
    t = np.flatnonzero(mask)
    s = np.sqrt(np.abs(dg[t]))
    i, j = net.throat_conns[t, 0], net.throat_conns[t, 1]
    ki, kj = ~net.outlets[i], ~net.outlets[j]
    cols = np.arange(t.size)
    return sp.csc_matrix(
        (np.r_[s[ki], -s[kj]], (np.r_[i[ki], j[kj]], np.r_[cols[ki], cols[kj]])),
        shape=(net.n_pores, t.size),
    )


def cholmod_timers(analyze, engine, b: np.ndarray, x_ours: np.ndarray):
    """CHOLMOD factors (simplicial, supernodal; its default ordering) of the engine's
    matrix A, timers of their numeric refactorization and solve, and their columns
    (nnz of L, largest difference of the solution from ours relative to max |x|)."""
    a = engine_matrix(engine)
    timers: dict[str, Callable[[], float]] = {}
    row: dict[str, Any] = {}
    scale = float(np.max(np.abs(x_ours)))
    for mode in ("simplicial", "supernodal"):
        fac = analyze(a, mode=mode)
        fac.cholesky_inplace(a)
        timers[f"cholmod_{mode}_refactor"] = timed(lambda fac=fac: fac.cholesky_inplace(a))
        # in batches of 10 as ours
        timers[f"cholmod_{mode}_solve"] = timed(lambda fac=fac: fac(b), batch=10)
        row[f"cholmod_{mode}_nnz_L"] = fac.L().nnz
        row[f"cholmod_{mode}_vs_ours_max_rel"] = float(np.max(np.abs(fac(b) - x_ours)) / scale)
    return timers, row


def cholmod_update(
    analyze, engine, b: np.ndarray, repeat: int, rel_change: float = 1e-5
) -> dict[str, Any]:
    """CHOLMOD's rank-k update + downdate of the simplicial factor of the engine's
    matrix (its updown needs one) that changes every nonzero throat conductance by a
    random relative amount in ±``rel_change`` (k = those throats), and the same for
    the first 64 throats; each timed against refactorizing (ms, in alternation) and
    checked against the factor of the changed matrix.  The rank at which an update
    costs one refactorization follows from the 64-throat one."""
    net = engine.network
    a = engine_matrix(engine)
    g = engine._st.g_now.copy()
    rng = np.random.default_rng(0)
    dg = g * rel_change * (2.0 * rng.random(g.size) - 1.0)
    live = g != 0.0
    fac = analyze(a, mode="simplicial")
    fac.cholesky_inplace(a)
    t_ref = float("inf")
    row: dict[str, Any] = {}
    for label, sel in (("k64", live & (np.cumsum(live) <= 64)), ("all", live)):
        up = _update_columns(net, dg, sel & (dg > 0))
        down = _update_columns(net, dg, sel & (dg < 0))

        def update(up=up, down=down) -> float:
            fac.cholesky_inplace(a)  # back to the factor of A, untimed
            t0 = time.perf_counter()
            fac.update_inplace(up)
            fac.update_inplace(down, subtract=True)
            return time.perf_counter() - t0

        t_up = float("inf")
        for k in range(repeat):  # alternating with a refactorization
            t_ref = min(t_ref, timed(lambda: fac.cholesky_inplace(a))())
            t_up = min(t_up, update())
            if k >= 1 and t_up > 2.0:  # the rank-79 600 update at n = 200: best of 2
                break
        update()
        g2 = np.where(sel, g + dg, g)
        a2 = network.laplacian(net.throat_conns, g2, net.n_pores, net.outlets, _ground(engine))
        ref = analyze(a2, mode="simplicial")
        ref.cholesky_inplace(a2)
        x_ref = ref(b)
        err = float(np.max(np.abs(fac(b) - x_ref)) / np.max(np.abs(x_ref)))
        row[f"cholmod_update_{label}_rank"] = up.shape[1] + down.shape[1]
        row[f"cholmod_update_{label}_ms"] = 1e3 * t_up
        row[f"cholmod_update_{label}_vs_refactor_max_rel"] = err
    row["cholmod_update_refactor_ms"] = 1e3 * t_ref
    row["cholmod_update_all_over_refactor"] = row["cholmod_update_all_ms"] / (1e3 * t_ref)
    per_column = row["cholmod_update_k64_ms"] / row["cholmod_update_k64_rank"]
    row["cholmod_update_breakeven_rank"] = 1e3 * t_ref / per_column
    return row


def _ground(engine) -> np.ndarray:
    """The diagonal ground terms of :func:`engine_matrix` (inlet stabilizer included)."""
    ground = engine._st.ground.copy()
    ground[engine.network.inlet] += engine._fs.stabilizer
    return ground


def sweep_counts(folder: Path) -> dict[str, dict[str, Any]]:
    """Per case of a finished sweep folder: events, coupling steps, the flow engine's
    numeric factorizations, and the run's wall, flow and mechanics times (s), from
    runs/<id>/summary.json."""
    counts = {}
    for path in sorted((folder / "runs").glob("*/summary.json")):
        s = json.loads(path.read_text())
        counts[path.parent.name] = {
            "events": s["events"],
            "coupling_steps": s["coupling_steps"],
            "factorizations": s["solver"]["flow_factorizations"],
            "run_wall_s": s["wall_time_s"]["total"],
            "run_flow_s": s["wall_time_s"]["flow"],
            "run_mechanics_s": s["wall_time_s"]["mechanics"],
            "breakthrough": s["breakthrough"],
        }
    return counts
