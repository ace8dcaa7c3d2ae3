"""Oracles for tests and benchmarks, like :mod:`numpy.testing`: the slow, obvious
versions of hmpnm's fast paths.  Nothing in hmpnm's production code imports this.

- :class:`ReferenceDrainage`: the dynamic drainage engine with SciPy solves.
- :func:`solve_chains_reference`: the spring backend's Hertz chains, vectorized.
- :func:`reference_invasion`: invasion percolation by the former heapq kernels.
- :data:`CONTACT_EXACT_NEWTON`, :data:`CONTACT_PREVIOUS`, :data:`CONTACT_SUPERLU`:
  the contact backend's exact-Newton, first-landed and SuperLU-only solver paths,
  as backend options; :data:`CONTACT_KRYLOV_MODIFIED` the off-lattice Newton–Krylov
  before its preconditioner was kept over solves, and :func:`scipy_krylov_solve` its
  GMRES by SciPy.
"""

from __future__ import annotations

from .contact import (
    CONTACT_EXACT_NEWTON,
    CONTACT_KRYLOV_MODIFIED,
    CONTACT_PREVIOUS,
    CONTACT_SUPERLU,
    scipy_krylov_solve,
)
from .drainage import ReferenceDrainage
from .invasion import reference_invasion
from .springs import solve_chains_reference

__all__ = [
    "CONTACT_EXACT_NEWTON",
    "CONTACT_KRYLOV_MODIFIED",
    "CONTACT_PREVIOUS",
    "CONTACT_SUPERLU",
    "ReferenceDrainage",
    "reference_invasion",
    "scipy_krylov_solve",
    "solve_chains_reference",
]
