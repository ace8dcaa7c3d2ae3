"""Pure pore-scale physics over numpy arrays, SI units throughout."""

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


def pore_volume(radius: float) -> float:
    """Volume of one lattice pore: a (2a)³ cell less one sphere's worth of solid, m³."""
    return (8.0 - 4.0 * np.pi / 3.0) * radius**3


#: Face area through which a pore's pressure pushes each of its four corner grains, per a²:
#: A = 2a² makes the forces momentum-consistent (MODEL.md §5).
FORCE_AREA_FACTOR = 2.0

#: Direction from a pore to its corner grains (lower-left, lower-right, upper-left, upper-right).
CORNER_SIGNS = np.array([[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]])


def pore_forces(
    pressure: ArrayLike, pore_particles: NDArray[np.int64], radius: float, n_particles: int
) -> FloatArray:
    """Fluid forces on the grains from pore pressures, N, shape (n_particles, 2).

    Pore k pushes each of its corner grains away from itself with p_k·A·(±1, ±1),
    A = 2a²: a uniform pressure gives no net force on an interior grain and a
    uniform gradient gives −∇p·(2a)²·d per grain (d the lattice spacing).
    """
    push = FORCE_AREA_FACTOR * radius**2 * np.asarray(pressure, dtype=float)
    idx = pore_particles.ravel()
    w = (push[:, None] * np.ones(4)).ravel()
    fx = np.bincount(idx, weights=w * np.tile(CORNER_SIGNS[:, 0], len(push)), minlength=n_particles)
    fy = np.bincount(idx, weights=w * np.tile(CORNER_SIGNS[:, 1], len(push)), minlength=n_particles)
    return np.column_stack([fx, fy])


def throat_radii(
    positions: ArrayLike,
    initial_positions: ArrayLike,
    throat_particles: NDArray[np.int64],
    throat_axis: NDArray[np.int64],
    initial_radius: ArrayLike,
    minimum_radius: float,
) -> FloatArray:
    """Throat radii after grain motion: r = max(r0 + (s − s0)/2, r_min), m.

    s is the axial separation of the grain pair flanking the throat (its
    y-separation for a pair stacked vertically), s0 its initial value.
    """
    x = np.asarray(positions, dtype=float).ravel()
    x0 = np.asarray(initial_positions, dtype=float).ravel()
    ia = 2 * throat_particles[:, 0] + throat_axis
    ib = 2 * throat_particles[:, 1] + throat_axis
    ds = (x[ib] - x[ia]) - (x0[ib] - x0[ia])
    return np.maximum(np.asarray(initial_radius, dtype=float) + 0.5 * ds, minimum_radius)


def force_matrix(pore_particles: NDArray[np.int64], radius: float, n_particles: int):
    """Sparse map from pore pressures (Pa) to grain forces: ``(M @ p).reshape(2, -1).T``
    equals :func:`pore_forces` (N); build once per network, apply every step."""
    import scipy.sparse as sp

    n_pores = pore_particles.shape[0]
    area = FORCE_AREA_FACTOR * radius**2
    rows = np.concatenate([pore_particles.ravel(), pore_particles.ravel() + n_particles])
    cols = np.tile(np.repeat(np.arange(n_pores), 4), 2)
    vals = area * np.concatenate(
        [np.tile(CORNER_SIGNS[:, 0], n_pores), np.tile(CORNER_SIGNS[:, 1], n_pores)]
    )
    return sp.csr_matrix((vals, (rows, cols)), shape=(2 * n_particles, n_pores))


def displacement_rmsd(u: FloatArray, v: FloatArray) -> float:
    """Root-mean-square distance between two displacement fields (N, 2), m."""
    return float(np.sqrt(np.mean(np.sum((u - v) ** 2, axis=1))))
