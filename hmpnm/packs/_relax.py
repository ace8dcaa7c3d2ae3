"""Numerics of ``random_pack``: the loose placement and the minimiser (L-BFGS from
:mod:`._lbfgs`, then Newton with the rattlers of :mod:`._rattlers` held) over the
enthalpy of :mod:`._enthalpy`.

Everything here is dimensionless: lengths in the mean radius a_ref, forces in
F_ref = σ'·T·a_ref (so the enthalpy's pressure term is Lx·Ly exactly), and the Hertz
law F = c √R* δ^{3/2} with c = (4/3) E* a_ref² / F_ref.  Walls sit at 0 and L.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from numba import njit
from numpy.typing import NDArray

from ._enthalpy import Enthalpy, pair_overlaps
from ._lbfgs import lbfgs
from ._rattlers import RATTLER_GAP, RATTLER_MOVE, clear_rattlers, contact_counts, find_rattlers

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@njit(cache=True)
def _rsa(radii, box, draws, x, placed, cursor):  # pragma: no cover - compiled
    """Random sequential addition: place grains ``placed``, ``placed`` + 1, … at the next
    draw (uniform in [0, 1)², mapped to [a, L − a]) that overlaps no placed grain.
    Returns (grains placed, draws used) when done or the draws run out."""
    n = radii.shape[0]
    cell = 2.0 * radii.max()
    nx = int(box[0] / cell) + 1
    ny = int(box[1] / cell) + 1
    cap = 16
    grid = np.full((nx * ny, cap), -1, dtype=np.int64)
    fill = np.zeros(nx * ny, dtype=np.int64)
    for k in range(placed):
        c = int(x[k, 1] / cell) * nx + int(x[k, 0] / cell)
        grid[c, fill[c]] = k
        fill[c] += 1
    while placed < n and cursor < draws.shape[0]:
        a = radii[placed]
        px = a + draws[cursor, 0] * (box[0] - 2.0 * a)
        py = a + draws[cursor, 1] * (box[1] - 2.0 * a)
        cursor += 1
        cx = int(px / cell)
        cy = int(py / cell)
        ok = True
        for oy in range(max(cy - 1, 0), min(cy + 2, ny)):
            for ox in range(max(cx - 1, 0), min(cx + 2, nx)):
                c = oy * nx + ox
                for q in range(fill[c]):
                    j = grid[c, q]
                    dx = x[j, 0] - px
                    dy = x[j, 1] - py
                    cut = radii[j] + a
                    if dx * dx + dy * dy < cut * cut:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        c = cy * nx + cx
        if ok and fill[c] < cap:
            x[placed, 0] = px
            x[placed, 1] = py
            grid[c, fill[c]] = placed
            fill[c] += 1
            placed += 1
    return placed, cursor


def loose_placement(
    rng: np.random.Generator,
    radii: FloatArray,
    box: FloatArray,
    draws_per_grain: int = 200,
    max_tries: int = 20,
) -> tuple[FloatArray, FloatArray]:
    """Random sequential addition of the grains, in index order, into the box: each
    centre is the first uniform draw in [a_i, L − a_i] that overlaps no placed grain.

    If ``draws_per_grain`` × N draws leave a grain without room (a small box, where
    the walls take much of the area, can block early), the box grows by 10 % and the
    addition starts again.  The draws come from ``rng`` in batches, so the result
    depends only on its state.  Returns (centres (N, 2), box)."""
    n = radii.shape[0]
    box = np.asarray(box, dtype=float).copy()
    for _ in range(max_tries):
        x = np.zeros((n, 2))
        placed, total = 0, 0
        while placed < n and total < draws_per_grain * n:
            draws = rng.random((4 * n, 2))
            total += draws.shape[0]
            placed, _ = _rsa(radii, box, draws, x, placed, 0)
        if placed == n:
            return x, box
        box *= 1.1
    raise RuntimeError(f"random sequential addition found no room for {n} grains")


def newton(
    ent: Enthalpy,
    x: FloatArray,
    box: FloatArray,
    free: BoolArray,
    tol: float,
    max_iter: int = 25,
) -> tuple[FloatArray, FloatArray, int, bool]:
    """Newton on ∇H = 0 over the free grains and the box (others held), sparse LU.

    Stops when every free grain's unbalanced force (|∂H/∂x_i|) and both box
    residuals are below ``tol``.  A step is halved until the residual norm drops (at
    most 30 times).  Returns (x, box, iterations, converged)."""
    n = x.shape[0]
    grains = (2 * np.flatnonzero(free)[:, None] + np.arange(2)[None, :]).ravel()
    dof = np.concatenate([grains, [2 * n, 2 * n + 1]])

    def residual(xx: FloatArray, bb: FloatArray) -> FloatArray:
        st = ent.evaluate(xx, bb)
        return np.concatenate([st.grad_x.ravel(), st.grad_box])[dof]

    def worst(rr: FloatArray) -> float:
        # a grain's unbalanced force is the norm of its two components
        return max(float(np.max(np.hypot(rr[:-2:2], rr[1:-2:2]), initial=0.0)), *np.abs(rr[-2:]))

    r = residual(x, box)
    for it in range(max_iter):
        if worst(r) < tol:
            return x, box, it, True
        k = ent.hessian(x, box)[dof][:, dof].tocsc()
        diag = k.diagonal()
        # a tiny diagonal shift keeps grains that lost their contacts from a singular solve
        shift = 1e-12 * float(np.max(np.abs(diag)))
        k = k + scipy.sparse.diags(np.full(dof.size, shift), format="csc")
        try:
            step = scipy.sparse.linalg.spsolve(k, -r)
        except RuntimeError:
            return x, box, it, False
        if not np.all(np.isfinite(step)) or float(step @ r) >= 0.0:
            return x, box, it, False
        norm0 = float(np.linalg.norm(r))
        t = 1.0
        for _ in range(30):
            z = np.concatenate([x.ravel(), box])
            z[dof] += t * step
            x_new, box_new = z[:-2].reshape(-1, 2), z[-2:]
            r_new = residual(x_new, box_new)
            if float(np.linalg.norm(r_new)) < norm0:
                break
            t *= 0.5
        else:
            return x, box, it, False
        x, box, r = x_new, box_new, r_new
    return x, box, max_iter, worst(r) < tol


@dataclass
class Relaxed:
    """A relaxed pack (dimensionless) and what it took."""

    x: FloatArray
    box: FloatArray
    rattler: BoolArray
    max_unbalanced: float  # largest |net force| on a non-rattler, F_ref units
    mean_force: float  # mean grain–grain contact force, F_ref units
    lbfgs_iterations: int
    newton_iterations: int
    neighbour_builds: int


def mean_contact_force(x: FloatArray, radii: FloatArray, pairs: IntArray, c: float) -> float:
    """Mean Hertz force c √R* δ^{3/2} over the pairs with δ > 0 (0 if none)."""
    delta = pair_overlaps(x, radii, pairs)
    on = delta > 0
    if not on.any():
        return 0.0
    p = pairs[on]
    rs = radii[p[:, 0]] * radii[p[:, 1]] / (radii[p[:, 0]] + radii[p[:, 1]])
    return float(np.mean(c * np.sqrt(rs) * delta[on] ** 1.5))


def unbalanced(ent: Enthalpy, x: FloatArray, box: FloatArray, free: BoolArray) -> float:
    """Largest |∂H/∂x_i| over the free grains and |∂H/∂L| over the two box lengths."""
    st = ent.evaluate(x, box)
    g = st.grad_x[free]
    return max(float(np.max(np.hypot(g[:, 0], g[:, 1]), initial=0.0)), *np.abs(st.grad_box))


def polish(
    ent: Enthalpy, x: FloatArray, box: FloatArray, tol: float, max_rounds: int = 6
) -> tuple[FloatArray, FloatArray, BoolArray, int, bool]:
    """Rounds of: rattlers (outside the contacts' 3-core) moved out of every overlap,
    then Newton on the other grains and the box to ``tol`` × the mean contact force.
    Done when the rattlers found after Newton are the ones held, and moving them off
    the grains Newton pushed onto them (by round-off) leaves the rest in tolerance.

    Returns (x, box, rattler, Newton iterations, converged)."""
    n, radii = x.shape[0], ent.radii

    def rattlers(xx: FloatArray, bb: FloatArray) -> BoolArray:
        contacts, _, wd = contact_counts(xx, radii, bb, ent.neighbours(xx))
        return find_rattlers(n, contacts, wd)

    its = 0
    rattler = rattlers(x, box)
    for _ in range(max_rounds):
        x, cleared = clear_rattlers(x, radii, box, rattler, gap=RATTLER_GAP, max_move=RATTLER_MOVE)
        if not cleared:
            break
        f_tol = tol * mean_contact_force(x, radii, ent.neighbours(x), ent.c)
        x, box, k, converged = newton(ent, x, box, ~rattler, f_tol)
        its += k
        if not converged:
            break
        found = rattlers(x, box)
        if np.array_equal(found, rattler):
            x, cleared = clear_rattlers(
                x, radii, box, rattler, gap=RATTLER_GAP, max_move=RATTLER_MOVE
            )
            if (
                cleared
                and np.array_equal(rattlers(x, box), rattler)
                and unbalanced(ent, x, box, ~rattler) < f_tol
            ):
                return x, box, rattler, its, True
        rattler = found
    return x, box, np.zeros(n, dtype=bool), its, False


def relax(
    radii: FloatArray,
    c: float,
    box0: FloatArray,
    x0: FloatArray,
    *,
    tol: float,
    skin: float = 0.4,
    max_iter: int = 200_000,
    max_rounds: int = 4,
) -> Relaxed:
    """Minimise H = U + Lx·Ly from centres x0 in box0 (dimensionless, F_ref = σ'·T·a_ref).

    1. L-BFGS over the centres in box units and one log-scale of the box (aspect
       held) to |∇H| < 1e-3: the walls compress the gas until it jams, without the
       box drifting in shape while nothing resists it.
    2. L-BFGS with both box lengths free to 1e-4 (the four wall stresses equalise).
    3. :func:`polish`: rattlers apart, Newton on the rest to ``tol`` × the mean
       contact force.  If that fails, back to 2 with a tenfold tighter gradient,
       ``max_rounds`` times at most.
    Raises RuntimeError (the caller names it) if that does not converge."""
    n = radii.shape[0]
    ent = Enthalpy(radii, c, skin)
    w = np.sqrt(n)  # the box variable's gradient is a sum over N grains: rescale it
    iters = {"lbfgs": 0, "newton": 0}

    def reduced(iso: bool, b0: FloatArray):
        def fun(z: FloatArray) -> tuple[float, FloatArray]:
            e = z[2 * n :] / w
            s = np.exp(np.array([e[0], e[0]]) if iso else e)
            x, box = z[: 2 * n].reshape(n, 2) * s, b0 * s
            st = ent.evaluate(x, box)
            ge = (np.sum(x * st.grad_x, axis=0) + box * st.grad_box) / w
            gb = ge[:1] + ge[1:] if iso else ge
            return st.enthalpy, np.concatenate([(st.grad_x * s).ravel(), gb])

        return fun

    def below(g_tol: float, b0: FloatArray):
        # grains: the force gradient in box units; box: the relative wall-stress error
        # (∂H/∂ε_k = L_k ∂H/∂L_k at balance, the pressure term being Lx·Ly)
        def done(z: FloatArray, g: FloatArray) -> bool:
            if float(np.max(np.abs(g[: 2 * n]))) >= g_tol:
                return False
            s = np.exp(z[2 * n :] / w)
            area = float(np.prod(b0 * (s if s.size == 2 else s[0])))
            return float(np.max(np.abs(g[2 * n :]))) * w / area < g_tol

        return done

    def minimise(x: FloatArray, box: FloatArray, g_tol: float, iso: bool) -> tuple:
        z0 = np.concatenate([x.ravel(), np.zeros(1 if iso else 2)])
        res = lbfgs(reduced(iso, box), z0, below(g_tol, box), max_iter=max_iter)
        iters["lbfgs"] += res.iterations
        e = res.z[2 * n :] / w
        s = np.exp(np.array([e[0], e[0]]) if iso else e)
        return res.z[: 2 * n].reshape(n, 2) * s, box * s

    def settle(x: FloatArray, box: FloatArray) -> tuple:
        g_tol = 1e-4
        for _ in range(max_rounds):
            x, box = minimise(x, box, g_tol, iso=False)
            # half the tolerance: the caller checks the SI pack against the final mean
            x, box, rattler, k, ok = polish(ent, x, box, 0.5 * tol)
            iters["newton"] += k
            if ok:
                return x, box, rattler
            g_tol *= 0.1
        raise RuntimeError(
            f"no equilibrium within {tol:g} of the mean contact force after {max_rounds} rounds"
        )

    x, box = minimise(x0, box0, 1e-3, iso=True)
    x, box, rattler = settle(x, box)
    st = ent.evaluate(x, box)
    unbalanced = float(np.max(np.linalg.norm(st.grad_x[~rattler], axis=1)))
    f_mean = mean_contact_force(x, radii, ent.neighbours(x), ent.c)
    return Relaxed(x, box, rattler, unbalanced, f_mean, iters["lbfgs"], iters["newton"], ent.builds)
