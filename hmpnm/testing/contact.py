"""Oracle options of the contact backend: its solver paths kept for comparison."""

from __future__ import annotations

from typing import Any

#: Exact Newton: the full tangent refactorized at every iteration, in double precision.
CONTACT_EXACT_NEWTON: dict[str, Any] = {
    "refresh_every": 0,
    "newton_tangent": "full",
    "newton_precision": "double",
}

#: The solver as first landed: the symmetric part of the tangent refactorized every 25
#: solves, whenever a contact changed between stick, slide and open, or when an
#: iteration reduced the residual by less than 0.3; double precision; SuperLU.
CONTACT_PREVIOUS: dict[str, Any] = {
    "refresh_every": 25,
    "stale_changes": 0,
    "sticky_full": False,
    "slow": 0.3,
    "newton_tangent": "sym",
    "newton_precision": "double",
    "factorization": "superlu",
}

#: SciPy's SuperLU for every factorization (what the backend uses without scikit-sparse;
#: the default factorizes a positive-definite tangent with CHOLMOD's LDLᵀ).
CONTACT_SUPERLU: dict[str, Any] = {"factorization": "superlu"}


def scipy_krylov_solve(a, prec_solve, b, rtol: float = 1e-8):
    """The contact backend's GMRES as first landed: SciPy's ``gmres`` (left
    preconditioned by ``prec_solve``, restart 60, 4 cycles, from x0 = M⁻¹b), the
    oracle of :func:`hmpnm.backends._cholmod.gmres_left`.  Returns (x, iterations)."""
    from scipy.sparse.linalg import LinearOperator, gmres

    n = a.shape[0]
    m = LinearOperator((n, n), matvec=prec_solve, dtype=float)
    count = [0]

    def cb(_):
        count[0] += 1

    x, _ = gmres(
        a, b, x0=prec_solve(b), rtol=rtol, atol=0.0, restart=60, maxiter=4, M=m,
        callback=cb, callback_type="pr_norm",
    )  # fmt: skip
    return x, count[0]


#: Off the lattice, the Newton–Krylov path before its preconditioner was kept over
#: solves: the whole tangent reused over iterations (modified Newton), its LDLᵀ
#: refactorized at every refresh and for the verdict at the end of most solves.
CONTACT_KRYLOV_MODIFIED: dict[str, Any] = {"krylov_newton": "modified"}
