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
