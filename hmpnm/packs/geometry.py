"""Geometry of pore polygons: areas, centres, volumes and the pressure-to-force map
(MODEL.md §12), SI units."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .cells import Cells

FloatArray = NDArray[np.float64]


def polygon_areas(positions: ArrayLike, cells: Cells) -> FloatArray:
    """Signed (positive counter-clockwise) area of every pore polygon, m²."""
    x = np.asarray(positions, dtype=float)
    p, q = x[cells.grains], x[cells.grains[cells.next_corner]]
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    return 0.5 * np.bincount(cells.corner_pore, weights=cross, minlength=cells.n_pores)


def polygon_centroids(positions: ArrayLike, cells: Cells) -> FloatArray:
    """Area centroid of every pore polygon, (Np, 2) m."""
    x = np.asarray(positions, dtype=float)
    p, q = x[cells.grains], x[cells.grains[cells.next_corner]]
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    pore = cells.corner_pore
    area = 0.5 * np.bincount(pore, weights=cross, minlength=cells.n_pores)
    cx = np.bincount(pore, weights=(p[:, 0] + q[:, 0]) * cross, minlength=cells.n_pores)
    cy = np.bincount(pore, weights=(p[:, 1] + q[:, 1]) * cross, minlength=cells.n_pores)
    return np.column_stack([cx, cy]) / (6.0 * area[:, None])


def interior_angles(positions: ArrayLike, cells: Cells) -> FloatArray:
    """The polygon's interior angle at every corner, rad (in ``cells.grains`` order)."""
    x = np.asarray(positions, dtype=float)
    c = x[cells.grains]
    u = x[cells.grains[cells.next_corner]] - c
    v = x[cells.grains[cells.prev_corner]] - c
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    dot = u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]
    return np.mod(np.arctan2(cross, dot), 2.0 * np.pi)


def sphere_lens_volume(ri: ArrayLike, rj: ArrayLike, s: ArrayLike) -> FloatArray:
    """Volume shared by two spheres of radii ri, rj at centre distance s (0 apart), m³."""
    ri, rj, s = (np.asarray(v, dtype=float) for v in (ri, rj, s))
    h = np.maximum(ri + rj - s, 0.0)
    s_ = np.maximum(s, 1e-300)
    return np.pi * h**2 * (s_**2 + 2.0 * s_ * (ri + rj) - 3.0 * (ri - rj) ** 2) / (12.0 * s_)


def cell_volumes(
    positions: ArrayLike, radii: ArrayLike, cells: Cells, thickness: float
) -> FloatArray:
    """Void volume of every pore cell: the prism T·A of its polygon less each corner
    sphere's wedge (θ_i/2π)(4/3)πa_i³, plus half the lens of every overlapping edge
    pair (subtracted twice by the two wedges), m³.  Exact while no sphere reaches an
    edge it is not on and T ≥ 2 max a_i."""
    x = np.asarray(positions, dtype=float)
    a = np.asarray(radii, dtype=float)
    g, gn = cells.grains, cells.grains[cells.next_corner]
    theta = interior_angles(x, cells)
    wedge = theta / (2.0 * np.pi) * (4.0 / 3.0) * np.pi * a[g] ** 3
    s = np.hypot(*(x[gn] - x[g]).T)
    lens = 0.5 * sphere_lens_volume(a[g], a[gn], s)
    per_corner = lens - wedge
    extra = np.bincount(cells.corner_pore, weights=per_corner, minlength=cells.n_pores)
    return thickness * polygon_areas(x, cells) + extra


def force_map(positions: ArrayLike, radii: ArrayLike, cells: Cells, thickness: float):
    """Sparse map from pore pressures (Pa) to grain forces (N): ``(M @ p).reshape(2, -1).T``.

    A pore's pressure pushes each corner grain i outward through the wetted arc of
    its surface between the cell's two edges at i: p·T·a_i·(n₁ + n₂), n₁, n₂ the
    outward unit normals of those edges (the chord of the arc, a_i along each edge,
    times T).  Each edge two pores share is pushed from both sides, so a uniform
    pressure leaves an interior grain unloaded; on the square lattice (T = 2a) this
    is exactly MODEL.md §5's p·2a²·(±1, ±1).  Built at the initial positions, once.
    """
    import scipy.sparse as sp

    x = np.asarray(positions, dtype=float)
    a = np.asarray(radii, dtype=float)
    g = cells.grains
    e = x[g[cells.next_corner]] - x[g]  # edge leaving each corner
    length = np.hypot(e[:, 0], e[:, 1])
    normal = np.column_stack([e[:, 1], -e[:, 0]]) / length[:, None]  # outward (CCW ring)
    both = normal + normal[cells.prev_corner]  # the corner's two edges
    weight = thickness * a[g]
    nq = x.shape[0]
    pore = cells.corner_pore
    rows = np.r_[g, g + nq]
    cols = np.r_[pore, pore]
    vals = np.r_[weight * both[:, 0], weight * both[:, 1]]
    keep = vals != 0.0
    return sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(2 * nq, cells.n_pores))
