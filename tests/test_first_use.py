"""First use: the symbolic Cholesky analysis, and compiling the step ahead of time."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hmpnm.case import resolve
from hmpnm.flow._cholesky import LaplacianCholesky
from hmpnm.jobs import precompile
from hmpnm.network import from_case

ROOT = Path(__file__).resolve().parents[1]


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    full = {**os.environ, **env}
    full["PYTHONPATH"] = os.pathsep.join([str(ROOT), full.get("PYTHONPATH", "")])
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        env=full,
        capture_output=True,
        text=True,
        timeout=900,
    )


def test_cholesky_pattern_and_values_are_those_of_the_dense_factor_1e12():
    """L's pattern from the symbolic analysis holds exactly the nonzeros of numpy's
    dense Cholesky factor of the same (permuted) matrix, diagonal first and rows
    rising in each column; the row patterns list them again by row; the numeric
    factor on it agrees with numpy's to 1e-12 relative."""
    net = from_case(resolve("S17").replace(**{"network.n": 7}))
    n, conns = net.n_pores, np.asarray(net.throat_conns, dtype=np.int64)
    outlets = np.asarray(net.outlets, dtype=bool)
    chol = LaplacianCholesky(conns, n, outlets, net.pressure_order)
    rng = np.random.default_rng(3)
    g = rng.uniform(0.5, 2.0, conns.shape[0])
    ground = rng.uniform(0.0, 0.1, n)
    a = np.zeros((n, n))
    for (i, j), gt in zip(conns, g, strict=True):
        for p, q in ((i, j), (j, i)):
            if not outlets[p]:
                a[p, p] += gt
                if not outlets[q]:
                    a[p, q] -= gt
    a[np.diag_indices(n)] += np.where(outlets, 0.0, ground)
    a[outlets, outlets] = 1.0
    perm = chol.perm
    dense = np.linalg.cholesky(a[np.ix_(perm, perm)])
    lp, li = chol._lp, chol._li
    pattern = {(int(li[p]), j) for j in range(n) for p in range(lp[j], lp[j + 1])}
    assert pattern == {(int(r), int(c)) for r, c in zip(*np.nonzero(dense), strict=True)}
    for j in range(n):
        col = li[lp[j] : lp[j + 1]]
        assert col[0] == j and np.all(np.diff(col) > 0)
    rp, rk, rpos = chol._rp, chol._rk, chol._rpos
    for j in range(n):
        ks = rk[rp[j] : rp[j + 1]]
        assert list(ks) == sorted(c for r, c in pattern if r == j and c != j)
        assert np.all(li[rpos[rp[j] : rp[j + 1]]] == j)
    chol.factor(g, ground)
    got = np.zeros((n, n))
    for j in range(n):
        got[li[lp[j] : lp[j + 1]], j] = chol._lx[lp[j] : lp[j + 1]]
    assert np.max(np.abs(got - dense)) <= 1e-12 * np.max(np.abs(dense))


@pytest.mark.slow
def test_ahead_of_time_signatures_are_the_ones_a_coupled_run_compiles(tmp_path):
    """Every (kernel, signature) the ahead-of-time compile lists is one a spring run
    of the dynamic engine calls, compiling lazily from an empty cache (a warm cache
    would load the step whole and compile none of its callees): a listed signature
    the run never uses would be compiled for nothing."""
    proc = _python(
        """
        from hmpnm.backends import spring
        from hmpnm.case import resolve
        from hmpnm.flow import _core
        from hmpnm.jobs.run import run

        run(resolve("S17").replace(**{"network.n": 6}), backend="spring")
        plan = _core.ahead_of_time()
        pairs = plan.child_first + plan.here + [plan.after] + plan.late + plan.child_last
        for kernel, sig in pairs + spring.ahead_of_time():
            used = [tuple(s) for s in kernel.signatures]
            print(kernel.py_func.__name__, tuple(sig) in used, used)
        """,
        NUMBA_CACHE_DIR=str(tmp_path / "numba"),
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 11
    assert all(line.split()[1] == "True" for line in lines), proc.stdout


def test_compile_ahead_is_off_with_the_environment_switch(monkeypatch):
    monkeypatch.setenv("HMPNM_COMPILE_AHEAD", "0")
    with precompile.start(dynamic=True) as ahead:
        assert ahead.proc is None
        ahead.wait()  # nothing to wait for
    monkeypatch.delenv("HMPNM_COMPILE_AHEAD")
    assert precompile.start(dynamic=False).proc is None


@pytest.mark.slow
def test_the_child_fills_an_empty_cache_that_another_process_then_loads(tmp_path):
    """``python -m hmpnm.jobs.precompile`` with an empty NUMBA_CACHE_DIR writes the
    step's cache entry; a second process then loads the step from it (a cache hit)
    and compiles none of the step's callees."""
    cache = str(tmp_path / "numba")
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")])
    child = subprocess.run(  # stdin at EOF: no parent share to wait for
        [sys.executable, "-m", "hmpnm.jobs.precompile"],
        env=env,
        stdin=subprocess.DEVNULL,
        timeout=900,
        check=False,
    )
    assert child.returncode == 0
    assert list(Path(cache).rglob("_step.step-*.nbi"))
    proc = _python(
        """
        from hmpnm.flow import _core
        (step, sig), = _core.ahead_of_time().child_last
        step.compile(sig)
        print(step.stats.cache_hits[sig], _core.interval.signatures)
        """,
        NUMBA_CACHE_DIR=cache,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split(None, 1) == ["1", "[]\n"]
