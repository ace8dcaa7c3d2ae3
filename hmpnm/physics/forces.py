"""The two maps of a coupling step (MODEL.md §5–6): pore pressures to grain
forces, grain positions to throat radii (SI)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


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
    throat_direction: ArrayLike,
    initial_radius: ArrayLike,
    minimum_radius: float,
) -> FloatArray:
    """Throat radii after grain motion: r = max(r0 + (s − s0)/2, r_min), m.

    s is the separation of the grain pair flanking the throat along the pair's
    initial direction ``throat_direction`` ((Nt, 2) unit vectors; to first order
    the change of its centre distance), s0 its initial value: on the square
    lattice exactly the axial separation of MODEL.md §5.
    """
    x = np.asarray(positions, dtype=float)
    x0 = np.asarray(initial_positions, dtype=float)
    e = np.asarray(throat_direction, dtype=float)
    a, b = throat_particles[:, 0], throat_particles[:, 1]
    d, d0 = x[b] - x[a], x0[b] - x0[a]
    s = d[:, 0] * e[:, 0] + d[:, 1] * e[:, 1]
    s0 = d0[:, 0] * e[:, 0] + d0[:, 1] * e[:, 1]
    return np.maximum(np.asarray(initial_radius, dtype=float) + 0.5 * (s - s0), minimum_radius)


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
