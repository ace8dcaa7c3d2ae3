"""The two maps of a coupling step (MODEL.md §5–6): pore pressures to grain
forces, grain positions to throat radii (SI)."""

from __future__ import annotations

from collections.abc import Callable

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


def throat_radius_rule(
    initial_positions: ArrayLike,
    throat_particles: NDArray[np.int64],
    throat_direction: ArrayLike,
    initial_radius: ArrayLike,
    minimum_radius: float,
) -> Callable[[FloatArray], FloatArray]:
    """:func:`throat_radii` as a function of the positions x (Nq, 2) m alone → (Nt,) m,
    bit for bit, with s0 and the pair indices taken once (build once per network).

    Where every direction is an axis, (1, 0) or (0, 1) (the square lattice), s is
    the difference of one coordinate: d·e with e = (1, 0) is dx·1 + dy·0 = dx
    exactly for finite dy (the sign of a zero dx aside, which s − s0 with s0 ≠ 0
    does not see)."""
    x0 = np.asarray(initial_positions, dtype=float)
    e = np.asarray(throat_direction, dtype=float)
    r0 = np.ascontiguousarray(initial_radius, dtype=float)
    r_min = float(minimum_radius)
    a = np.ascontiguousarray(throat_particles[:, 0], dtype=np.int64)
    b = np.ascontiguousarray(throat_particles[:, 1], dtype=np.int64)
    d0 = x0[b] - x0[a]
    s0 = d0[:, 0] * e[:, 0] + d0[:, 1] * e[:, 1]
    ex = (e[:, 0] == 1.0) & (e[:, 1] == 0.0)
    ey = (e[:, 0] == 0.0) & (e[:, 1] == 1.0)
    if np.all(ex | ey):
        ax = ey.astype(np.int64)
        ia, ib = 2 * a + ax, 2 * b + ax  # into the flat (x0, y0, x1, y1, ...) positions

        def rule(x: FloatArray) -> FloatArray:
            flat = np.ascontiguousarray(x, dtype=float).ravel()
            s = flat.take(ib) - flat.take(ia)
            return np.maximum(r0 + 0.5 * (s - s0), r_min)

        return rule
    e0, e1 = np.ascontiguousarray(e[:, 0]), np.ascontiguousarray(e[:, 1])

    def general(x: FloatArray) -> FloatArray:
        flat = np.ascontiguousarray(x, dtype=float).ravel()
        dx = flat.take(2 * b) - flat.take(2 * a)
        dy = flat.take(2 * b + 1) - flat.take(2 * a + 1)
        return np.maximum(r0 + 0.5 * (dx * e0 + dy * e1 - s0), r_min)

    return general
