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


# -- Hertz–Mindlin contact law of the DEM engines (MODEL.md §11) -------------------------


def young_modulus(effective_modulus: float, poisson_ratio: float) -> float:
    """Grain Young's modulus Y = 2(1 − ν²)E* the DEM templates give both engines, Pa."""
    return 2.0 * (1.0 - poisson_ratio**2) * effective_modulus


def mindlin_shear_modulus(effective_modulus: float, poisson_ratio: float) -> float:
    """Effective shear modulus G* = G / (2(2 − ν)), G = Y / (2(1 + ν)), Pa.

    This is LIGGGHTS' ``model hertz tangential history`` constant for two equal
    spheres and YADE's ``Ip2_FrictMat_FrictMat_MindlinPhys`` (kso = 2√(4R*)·G/(2 − ν),
    ks = kso √δ, the same 8G*√(R*δ)).  Equal to (1 − ν)E* / (2(2 − ν))."""
    g = young_modulus(effective_modulus, poisson_ratio) / (2.0 * (1.0 + poisson_ratio))
    return g / (2.0 * (2.0 - poisson_ratio))


def mindlin_stiffness(
    overlap: ArrayLike, effective_modulus: float, poisson_ratio: float, radius: float
) -> FloatArray:
    """Mindlin tangential stiffness kt = 8 G* √(R* δ), R* = a/2, N/m (0 where δ ≤ 0).

    overlap δ in m, E* in Pa, a in m."""
    h = np.maximum(np.asarray(overlap, dtype=float), 0.0)
    gs = mindlin_shear_modulus(effective_modulus, poisson_ratio)
    return 8.0 * gs * np.sqrt(radius / 2.0 * h)


def coulomb_tangential(
    shear: ArrayLike, kt: ArrayLike, normal_force: ArrayLike, friction: float
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Tangential force of a contact with tangential displacement ``shear`` s (m):
    Ft = −kt·s, capped at |Ft| ≤ μ Fn (Coulomb).  Returns (Ft N, the history s kept
    after the cap m, sliding mask): when capped, s is rescaled to |s| = μ Fn / kt with
    its sign, as LIGGGHTS does; an open contact (kt = 0) keeps s = 0."""
    s = np.asarray(shear, dtype=float)
    k = np.asarray(kt, dtype=float)
    fn = np.maximum(np.asarray(normal_force, dtype=float), 0.0)
    cap = friction * fn
    ft = -k * s
    sliding = np.abs(ft) > cap
    ft = np.where(sliding, -np.sign(s) * cap, ft)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_kept = np.where(sliding, np.where(k > 0, -ft / k, 0.0), s)
    s_kept = np.where(k > 0, s_kept, 0.0)
    return ft, s_kept, sliding
