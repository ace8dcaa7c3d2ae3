"""L-BFGS for ``random_pack`` (:mod:`hmpnm.packs._relax`): the two-loop recursion and
the dot products as numba loops (no threaded BLAS), Armijo backtracking in Python."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass
class LbfgsResult:
    """Where :func:`lbfgs` stopped and why."""

    z: FloatArray
    f: float
    g: FloatArray
    iterations: int
    evaluations: int
    converged: bool


@njit(cache=True)
def _dot(a, b):  # pragma: no cover - compiled
    """a·b by a plain loop: no threaded BLAS (slow on a busy machine, and its
    summation order may depend on the thread count)."""
    acc = 0.0
    for k in range(a.shape[0]):
        acc += a[k] * b[k]
    return acc


@njit(cache=True)
def _direction(s_hist, y_hist, rho, order, g):  # pragma: no cover - compiled
    """L-BFGS two-loop recursion: −H·g from the stored pairs, ``order`` oldest first."""
    q = g.copy()
    m = order.shape[0]
    alpha = np.empty(m)
    for k in range(m - 1, -1, -1):
        i = order[k]
        alpha[k] = rho[i] * _dot(s_hist[i], q)
        q -= alpha[k] * y_hist[i]
    if m > 0:
        last = order[m - 1]
        q *= 1.0 / (rho[last] * _dot(y_hist[last], y_hist[last]))
    for k in range(m):
        i = order[k]
        beta = rho[i] * _dot(y_hist[i], q)
        q += (alpha[k] - beta) * s_hist[i]
    return -q


def lbfgs(
    fun,
    z0: FloatArray,
    done,
    *,
    max_iter: int,
    memory: int = 10,
    max_step: float = 0.1,
) -> LbfgsResult:
    """Minimise ``fun(z) -> (f, g)`` by L-BFGS (two-loop recursion, Armijo backtracking).

    Stops when ``done(z, g)`` is true or after ``max_iter`` iterations.  A step moves no
    variable by more than ``max_step`` (the line search starts there at most), so no
    grain jumps across a neighbour in one step; pairs with s·y ≤ 0 are not stored."""
    z = z0.copy()
    f, g = fun(z)
    evals = 1
    s_hist = np.zeros((memory, z.size))
    y_hist = np.zeros((memory, z.size))
    rho = np.zeros(memory)
    order: list[int] = []  # slots of the stored pairs, oldest first
    stall = 0
    for it in range(max_iter):
        if done(z, g):
            return LbfgsResult(z, f, g, it, evals, True)
        p = _direction(s_hist, y_hist, rho, np.array(order, dtype=np.int64), g)
        slope = _dot(p, g)
        if slope >= 0.0:  # not a descent direction: restart from steepest descent
            order.clear()
            p = -g
            slope = -_dot(g, g)
        big = float(np.max(np.abs(p)))
        t = min(1.0, max_step / big) if big > 0 else 1.0
        for _ in range(60):
            z_new = z + t * p
            f_new, g_new = fun(z_new)
            evals += 1
            if f_new <= f + 1e-4 * t * slope:
                break
            t *= 0.5
        else:
            return LbfgsResult(z, f, g, it, evals, False)
        if f - f_new <= 1e-15 * abs(f):
            stall += 1
            if stall >= 20:  # at round-off: no further progress is measurable
                z, f, g = z_new, f_new, g_new
                return LbfgsResult(z, f, g, it + 1, evals, done(z, g))
        else:
            stall = 0
        s_k, y_k = z_new - z, g_new - g
        sy = _dot(s_k, y_k)
        if sy > 1e-12 * np.sqrt(_dot(s_k, s_k) * _dot(y_k, y_k)):
            slot = order.pop(0) if len(order) == memory else len(order)
            s_hist[slot], y_hist[slot], rho[slot] = s_k, y_k, 1.0 / sy
            order.append(slot)
        z, f, g = z_new, f_new, g_new
    return LbfgsResult(z, f, g, max_iter, evals, done(z, g))
