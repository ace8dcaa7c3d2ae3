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
    Newton's convergence check refreshes the tangent)."""

    dtype = np.dtype(np.float64)

    def __init__(self, a: sp.csc_matrix, prec: LdlFactor, rtol: float = 1e-8) -> None:
        from scipy.sparse.linalg import LinearOperator

        self.a = a.tocsr()
        self.prec = prec
        self.rtol = rtol
        n = a.shape[0]
        self._m = LinearOperator((n, n), matvec=prec.solve, dtype=np.float64)
        self.iterations = 0

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """a⁻¹ b by preconditioned GMRES, started from the preconditioner's solve."""
        from scipy.sparse.linalg import gmres

        count = [0]

        def cb(_):
            count[0] += 1

        x, _ = gmres(
            self.a, b, x0=self.prec.solve(b), rtol=self.rtol, atol=0.0, restart=60,
            maxiter=4, M=self._m, callback=cb, callback_type="pr_norm",
        )  # fmt: skip
        self.iterations += count[0]
        return x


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
