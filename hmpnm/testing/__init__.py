"""Oracles for tests and benchmarks, like :mod:`numpy.testing`: the slow, obvious
versions of hmpnm's fast paths.  Nothing in hmpnm's production code imports this.

- :class:`ReferenceDrainage`: the dynamic drainage engine with SciPy solves.
- :func:`solve_chains_reference`: the spring backend's Hertz chains, vectorized.
- :func:`reference_invasion`: invasion percolation by the former heapq kernels.
"""

from __future__ import annotations

from .drainage import ReferenceDrainage
from .invasion import reference_invasion
from .springs import solve_chains_reference

__all__ = ["ReferenceDrainage", "reference_invasion", "solve_chains_reference"]
