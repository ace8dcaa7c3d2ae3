"""Grain contacts: Hertz normal force, stiffness and overlap; the confined state (SI)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def hertz_force(overlap: ArrayLike, effective_modulus: float, radius: float) -> FloatArray:
    """Normal Hertz force between two equal spheres, (4/3) E* √(a/2) h^{3/2}, N.

    overlap h in m (zero force for h ≤ 0: no tension), E* in Pa, a in m.
    """
    h = np.maximum(np.asarray(overlap, dtype=float), 0.0)
    return (4.0 / 3.0) * effective_modulus * np.sqrt(radius / 2.0) * h**1.5


def hertz_stiffness(overlap: ArrayLike, effective_modulus: float, radius: float) -> FloatArray:
    """Tangent normal stiffness dF/dh = 2 E* √(a h / 2), N/m (the paper's Eq. 1)."""
    h = np.maximum(np.asarray(overlap, dtype=float), 0.0)
    return 2.0 * effective_modulus * np.sqrt(radius * h / 2.0)


def hertz_overlap(force: ArrayLike, effective_modulus: float, radius: float) -> FloatArray:
    """Inverse of :func:`hertz_force`: the overlap h that carries ``force`` (N), m."""
    f = np.maximum(np.asarray(force, dtype=float), 0.0)
    return (3.0 * f / (4.0 * effective_modulus * np.sqrt(radius / 2.0))) ** (2.0 / 3.0)


def confining_contact_force(radius: float, confining_stress: float) -> float:
    """Contact force carried by every contact under σ' on (2a)² faces: F0 = 4a²σ', N."""
    return 4.0 * radius**2 * confining_stress


def initial_contraction(radius: float, effective_modulus: float, confining_stress: float) -> float:
    """Initial Hertz overlap h0 of every contact under the confining stress, m."""
    f0 = confining_contact_force(radius, confining_stress)
    return float(hertz_overlap(f0, effective_modulus, radius))
