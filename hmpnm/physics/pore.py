"""Pore-scale flow physics: throat conductance, entry pressure, pore volume (SI)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def conductance(radius: ArrayLike, length: ArrayLike, viscosity: ArrayLike) -> FloatArray:
    """Hagen–Poiseuille throat conductance g = π r⁴ / (8 μ L), m³/(s·Pa).

    radius and length in m, viscosity in Pa·s.
    """
    r = np.asarray(radius, dtype=float)
    return (
        np.pi * r**4 / (8.0 * np.asarray(viscosity, dtype=float) * np.asarray(length, dtype=float))
    )


def entry_pressure(
    radius: ArrayLike, interfacial_tension: float, contact_angle: float = 0.0
) -> FloatArray:
    """Young–Laplace entry pressure of a cylindrical throat, 2γ cosθ / r, Pa."""
    return 2.0 * interfacial_tension * np.cos(contact_angle) / np.asarray(radius, dtype=float)


def pore_volume(radius: float) -> float:
    """Volume of one lattice pore: a (2a)³ cell less one sphere's worth of solid, m³."""
    return (8.0 - 4.0 * np.pi / 3.0) * radius**3
