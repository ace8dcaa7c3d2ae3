"""CHOLMOD's simplicial LDLᵀ (SuiteSparse, through scikit-sparse) of the contact
tangent's symmetric part: the factorization Newton reuses where the pack is
positive definite.  Optional: without scikit-sparse the contact backend factorizes
with SciPy's SuperLU, as it did before (``factorization = "superlu"``).

On S17 at n = 50 (7 399 free DOFs) a run coupled at every event takes 1.48× less
mechanics time than with SuperLU (benchmarks/bench_contact.py part ``cost``);
ad-hoc timings of recorded tangents: one solve 0.34 ms against SuperLU's 0.74 ms,
a factorization ~13 ms against 19–35 ms."""

from __future__ import annotations

import functools
import importlib.util

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray


@functools.cache
def available() -> bool:
    """Whether scikit-sparse's CHOLMOD imports here (tried once, on first call: a
    build whose libcholmod went missing counts as absent)."""
    if importlib.util.find_spec("sksparse") is None:
        return False
    try:
        import sksparse.cholmod  # noqa: F401
    except Exception:  # ImportError, OSError, a binary-incompatible build's ValueError
        return False
    return True


def default_factorization() -> str:
    """The contact backend's factorization where none is asked for."""
    return "cholmod" if available() else "superlu"


class LdlFactor:
    """A CHOLMOD LDLᵀ factor with the SuperLU-like face Newton uses: ``solve`` and
    ``dtype``."""

    dtype = np.dtype(np.float64)

    def __init__(self, factor) -> None:
        self._factor = factor

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """A⁻¹ b for one right-hand side."""
        return self._factor.solve_A(b)


class KrylovSolve:
    """The SuperLU-like face (``solve``, ``dtype``) of GMRES on a non-symmetric
    matrix ``a`` preconditioned by an LDLᵀ factor ``prec`` of a nearby symmetric
    one: the contact tangent with sliding contacts, preconditioned by its elastic
    comparison pack's symmetric part, which differs from it by a few rows per
    sliding contact.  Solves to ``rtol`` of the right-hand side (a direct solve's
    accuracy on these poorly conditioned tangents); a solve that does not get there
    in ``maxiter`` restarts returns GMRES's last iterate (an inexact Newton step:
    Newton's convergence check refreshes the tangent).  ``last_iterations`` and
    ``converged`` tell how the last solve went."""

    dtype = np.dtype(np.float64)

    def __init__(self, a: sp.csc_matrix, prec: LdlFactor, rtol: float = 1e-8) -> None:
        self.a = a
        self.prec = prec
        self.rtol = rtol
        self.iterations = 0
        self.last_iterations = 0
        self.converged = True

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """a⁻¹ b by preconditioned GMRES, started from the preconditioner's solve."""
        x, its, ok = gmres_left(self.a, self.prec.solve, b, self.rtol, restart=60, maxiter=4)
        self.iterations += its
        self.last_iterations, self.converged = its, ok
        return x


def gmres_left(
    a: sp.spmatrix, psolve, b: NDArray[np.float64], rtol: float, restart: int, maxiter: int
) -> tuple[NDArray[np.float64], int, bool]:
    """Left-preconditioned restarted GMRES from x0 = M⁻¹b, stopped where the
    preconditioned residual is below ``rtol``·|M⁻¹b| (SciPy's ``gmres`` criterion
    with atol = 0), at most ``maxiter`` cycles of ``restart`` iterations.
    Orthogonalization by classical Gram–Schmidt done twice (as stable as modified
    Gram–Schmidt, in matrix–vector products).  Returns (x, iterations, converged)."""
    n = b.shape[0]
    mb = psolve(b)
    x = mb.copy()
    ptol = float(np.linalg.norm(mb)) * rtol
    if not float(np.linalg.norm(b)) > 0.0:
        return np.zeros(n), 0, True
    eps = float(np.finfo(np.float64).eps)
    its = 0
    v = np.empty((restart + 1, n))
    for _ in range(maxiter):
        z = psolve(b - a @ x)
        beta = float(np.linalg.norm(z))
        if beta <= ptol:
            return x, its, True
        v[0] = z / beta
        h = np.zeros((restart + 1, restart))
        g = np.zeros(restart + 1)
        g[0] = beta
        cs, sn = np.zeros(restart), np.zeros(restart)
        done, m = False, 0
        for j in range(restart):
            w = psolve(a @ v[j])
            h0 = float(np.linalg.norm(w))
            basis = v[: j + 1]
            hj = basis @ w
            w -= hj @ basis
            h2 = basis @ w
            w -= h2 @ basis
            hj += h2
            hn = float(np.linalg.norm(w))
            col = np.empty(j + 2)
            col[: j + 1] = hj
            col[j + 1] = hn
            breakdown = hn <= eps * h0
            if not breakdown:
                v[j + 1] = w / hn
            for k in range(j):  # the earlier rotations on the new column
                c, s = cs[k], sn[k]
                col[k], col[k + 1] = c * col[k] + s * col[k + 1], -s * col[k] + c * col[k + 1]
            rho = float(np.hypot(col[j], col[j + 1]))
            c, s = (col[j] / rho, col[j + 1] / rho) if rho > 0.0 else (1.0, 0.0)
            cs[j], sn[j] = c, s
            col[j], col[j + 1] = rho, 0.0
            h[: j + 2, j] = col
            g[j], g[j + 1] = c * g[j], -s * g[j]
            its += 1
            m = j + 1
            if abs(g[j + 1]) <= ptol or breakdown:
                done = True
                break
        y = _upper_solve(h[:m, :m], g[:m])
        x += y @ v[:m]
        if done:
            return x, its, True
    z = psolve(b - a @ x)
    return x, its, bool(float(np.linalg.norm(z)) <= ptol)


def _upper_solve(r: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
    """r⁻¹ g for an upper triangular r (a zero pivot's unknown set to 0)."""
    m = len(g)
    y = np.zeros(m)
    for i in range(m - 1, -1, -1):
        if r[i, i] != 0.0:
            y[i] = (g[i] - r[i, i + 1 :] @ y[i + 1 :]) / r[i, i]
    return y


class SymmetricFactorizer:
    """LDLᵀ factorizations of symmetric matrices, the symbolic analysis (AMD
    ordering) kept while the sparsity pattern stays the same."""

    def __init__(self) -> None:
        from sksparse.cholmod import analyze  # an optional dependency: imported on use

        self._analyze = analyze
        self._analysis = None
        self._pattern: tuple[NDArray, NDArray] | None = None

    def factor(self, a: sp.csc_matrix, pivot_tol: float) -> LdlFactor | None:
        """The LDLᵀ of the symmetric CSC matrix ``a`` if every pivot of D exceeds
        ``pivot_tol`` × the largest (positive definite); None otherwise (an
        indefinite, singular or failed factorization: the caller's SuperLU judges)."""
        from sksparse.cholmod import CholmodError

        a = a.tocsc()
        a.sort_indices()
        same = (
            self._pattern is not None
            and np.array_equal(self._pattern[0], a.indptr)
            and np.array_equal(self._pattern[1], a.indices)
        )
        if not same:
            self._analysis = self._analyze(a, mode="simplicial", ordering_method="amd")
            self._pattern = (a.indptr.copy(), a.indices.copy())
        try:
            f = self._analysis.cholesky(a)
        except CholmodError:
            return None
        d = f.D()
        if d.size == 0 or not np.all(np.isfinite(d)):
            return None
        if np.count_nonzero(d <= pivot_tol * float(np.abs(d).max())):
            return None
        return LdlFactor(f)
