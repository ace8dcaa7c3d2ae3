"""Pore-scale flow physics: throat conductance, entry pressure, pore volume (SI)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numba import njit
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


#: Cell thickness (the slab the quasi-2D lattice lives in) per grain radius a: 2a (MODEL.md §1).
CELL_THICKNESS_FACTOR = 2.0

#: Floor of a moving pore volume, as a fraction of its initial volume (MODEL.md §1: never ≤ 0).
MIN_VOLUME_FRACTION = 0.01

#: A pore's corner grains (network order lower-left, lower-right, upper-left, upper-right)
#: walked counter-clockwise round the cell.
_CCW = (0, 1, 3, 2)

SOLIDS = ("sphere", "disc")


def cell_volume(
    corners: ArrayLike, grain_radius: float, thickness: float, solid: str = "sphere"
) -> FloatArray:
    """Pore volume of quadrilateral cells from their four grain centres, m³.

    ``corners`` (..., 4, 2) in m, in the network's corner order (lower-left,
    lower-right, upper-left, upper-right).  The volume is the prism of the
    quadrilateral (shoelace area × ``thickness``) less the grain wedge inside it at
    each corner — the sector of angle φ (the cell's interior angle there): a³·2φ/3
    for spheres of radius a centred in the slab (``thickness`` ≥ 2a), a²φ/2 ×
    thickness for discs (cylinders through the slab) — plus, for each edge whose
    grains overlap (centre distance s < 2a), the half of their lens that lies in the
    cell, which the two wedges subtracted twice.

    Exact while the cell is convex, no grain reaches a cell edge it is not on
    (corner-to-far-edge distances ≥ a) and diagonal grains do not overlap (both
    hold on the lattice within the model's validity limits).  At spacing 2a
    (touching spheres) a square cell has (8 − 4π/3) a³, :func:`pore_volume`.
    """
    if solid not in SOLIDS:
        raise ValueError(f"solid = {solid!r}: must be one of {SOLIDS}")
    a = float(grain_radius)
    h = float(thickness)
    if solid == "sphere" and h < 2.0 * a:
        raise ValueError(f"thickness = {h!r} m: spheres of radius {a!r} m need ≥ 2a")
    c = np.asarray(corners, dtype=float)
    ring = [c[..., k, :] for k in _CCW]  # counter-clockwise
    edges = [ring[(k + 1) % 4] - ring[k] for k in range(4)]
    d1, d2 = ring[2] - ring[0], ring[3] - ring[1]
    area = 0.5 * (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0])  # shoelace
    angles = 0.0
    lens = 0.0
    for k in range(4):
        u, v = edges[k], -edges[k - 1]  # from corner k to its next and previous corners
        cross = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
        dot = u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]
        angles = angles + np.mod(np.arctan2(cross, dot), 2.0 * np.pi)  # interior angle
        s = np.minimum(np.hypot(u[..., 0], u[..., 1]), 2.0 * a)
        if solid == "sphere":
            lens = lens + np.pi * (4.0 * a + s) * (2.0 * a - s) ** 2 / 12.0
        else:
            lens = lens + h * (
                2.0 * a**2 * np.arccos(s / (2.0 * a)) - 0.5 * s * np.sqrt(4.0 * a**2 - s**2)
            )
    if solid == "sphere":
        wedges = (2.0 / 3.0) * a**3 * angles
    else:
        wedges = 0.5 * a**2 * h * angles
    return h * area - wedges + 0.5 * lens


#: A mirror line of the domain: (axis, pores, line) — axis 0 for the vertical line
#: x = line (m), 1 for the horizontal y = line; pores (Np,) bool, the cells it halves.
Mirror = tuple[int, NDArray[np.bool_], float]


def corner_map(
    pore_particles: NDArray[np.int64], mirrors: Sequence[Mirror] = ()
) -> tuple[NDArray[np.int64], FloatArray, FloatArray]:
    """How to read every pore's four corners, mirrored where a mirror line halves
    its cell (:func:`mirrored_corners`), from flat grain positions: (index, sign,
    offset), each (4, 2, Np), with corner k's coordinate d = offset + sign ·
    positions.ravel()[index] (m).  Build once per network."""
    pp = np.asarray(pore_particles, dtype=np.int64)
    index = np.stack([np.stack([2 * pp[:, k], 2 * pp[:, k] + 1]) for k in range(4)])
    sign = np.ones(index.shape)
    offset = np.zeros(index.shape)
    for axis, pores, line in mirrors:
        # beyond a vertical line: lower-right, upper-right from lower-left, upper-left;
        # beyond a horizontal one: upper-left, upper-right from lower-left, lower-right
        out, src = ((1, 3), (0, 2)) if axis == 0 else ((2, 3), (0, 1))
        for o, i in zip(out, src, strict=True):
            index[o][:, pores] = index[i][:, pores]
            sign[o][:, pores] = sign[i][:, pores]
            offset[o][:, pores] = offset[i][:, pores]
            sign[o, axis, pores] *= -1.0
            offset[o, axis, pores] = 2.0 * line - offset[o, axis, pores]
    return index, sign, offset


def mirrored_corners(
    positions: ArrayLike,
    pore_particles: NDArray[np.int64],
    mirrors: Sequence[Mirror] = (),
) -> FloatArray:
    """Each pore's four corner-grain positions (Np, 4, 2), m, with the corners of a
    cell a mirror line halves replaced by the mirror images of its in-domain ones
    (the cell of the full symmetric problem, whose in-domain part is its share)."""
    index, sign, offset = corner_map(pore_particles, mirrors)
    flat = np.asarray(positions, dtype=float).ravel()
    return np.transpose(offset + sign * flat[index], (2, 0, 1))


def _cell_volume_kdn(c: FloatArray, a: float) -> FloatArray:
    """lattice_cell_volume over corners laid out (4 corners, 2 coordinates, ...)."""
    gx, gy = c[:, 0], c[:, 1]
    area = 0.5 * ((gx[3] - gx[0]) * (gy[2] - gy[1]) - (gy[3] - gy[0]) * (gx[2] - gx[1]))
    lens = np.zeros(area.shape)
    for i, j in ((0, 1), (1, 3), (3, 2), (2, 0)):
        s = np.minimum(np.hypot(gx[j] - gx[i], gy[j] - gy[i]), 2.0 * a)
        lens += (4.0 * a + s) * (2.0 * a - s) ** 2
    h = CELL_THICKNESS_FACTOR * a
    return h * area - (4.0 / 3.0) * np.pi * a**3 + (np.pi / 24.0) * lens


def lattice_cell_volume(corners: ArrayLike, grain_radius: float) -> FloatArray:
    """:func:`cell_volume` of cells (..., 4, 2) of spheres in a 2a slab, m³: the
    same value for every simple (non-self-intersecting) cell, whose interior angles
    sum to 2π — the wedges are one sphere, (4/3)πa³ — without the angles (3× faster)."""
    c = np.moveaxis(np.asarray(corners, dtype=float), (-2, -1), (0, 1))
    return _cell_volume_kdn(c, float(grain_radius))


def moving_pore_volumes(
    positions: ArrayLike,
    initial_positions: ArrayLike,
    pore_particles: NDArray[np.int64],
    initial_volume: ArrayLike,
    share: ArrayLike,
    grain_radius: float,
    mirrors: Sequence[Mirror] = (),
    floor_fraction: float = MIN_VOLUME_FRACTION,
    initial_cell_volume: ArrayLike | None = None,
    corners: tuple[NDArray[np.int64], FloatArray, FloatArray] | None = None,
) -> FloatArray:
    """Pore volumes after grain motion, m³: V = max(V0 + share·(Vc(x) − Vc(x0)), floor·V0).

    Vc is the cell volume of each pore's four grains (:func:`lattice_cell_volume`
    of :func:`mirrored_corners`: a cell that a mirror line halves is the full
    symmetric cell of its in-domain grains), positions (Nq, 2) in m; V0 the initial
    volumes (the paper's (8 − 4π/3) a³ × share), share the pore's fraction inside
    the domain (½ or ¼ on the quarter domain's mirror lines).  Equal to V0 at zero
    displacement, and it changes by the cell's exact geometric dilation.
    ``initial_cell_volume`` (Vc(x0)) and ``corners`` (:func:`corner_map` of
    pore_particles and mirrors), if the caller keeps them (else recomputed).
    """
    a = float(grain_radius)
    index, sign, offset = corner_map(pore_particles, mirrors) if corners is None else corners

    def vc(x: ArrayLike) -> FloatArray:
        return _cell_volume_kdn(offset + sign * np.asarray(x, dtype=float).ravel()[index], a)

    vc0 = vc(initial_positions) if initial_cell_volume is None else initial_cell_volume
    dv = vc(positions) - np.asarray(vc0, dtype=float)
    v0 = np.asarray(initial_volume, dtype=float)
    return np.maximum(v0 + np.asarray(share, dtype=float) * dv, floor_fraction * v0)


@njit(cache=True)
def _moving_volumes_into(
    flat,
    corner_idx,
    corner_sign,
    corner_off,
    edge_ends,
    pore_corner,
    pore_edge,
    a,
    sphere,
    v0,
    share,
    vc0,
    floor_v0,
    cx,
    cy,
    edge_len,
    out,
):  # pragma: no cover - compiled
    """Compiled :func:`moving_pore_volumes` on shared corners and edges: each distinct
    corner coordinate (offset + sign · position) once, each distinct edge's length
    once (hypot is even in each argument, so an edge walked the other way has the
    same length bit for bit), then per pore the operations of
    :func:`_cell_volume_kdn` in its order."""
    two_a = 2.0 * a
    four_a = 4.0 * a
    h = CELL_THICKNESS_FACTOR * a
    lens_c = np.pi / 24.0
    for c in range(cx.size):
        cx[c] = corner_off[c, 0] + corner_sign[c, 0] * flat[corner_idx[c, 0]]
        cy[c] = corner_off[c, 1] + corner_sign[c, 1] * flat[corner_idx[c, 1]]
    for e in range(edge_len.size):
        i = edge_ends[e, 0]
        j = edge_ends[e, 1]
        edge_len[e] = min(np.hypot(cx[j] - cx[i], cy[j] - cy[i]), two_a)
    for p in range(v0.size):
        c0, c1, c2, c3 = pore_corner[p, 0], pore_corner[p, 1], pore_corner[p, 2], pore_corner[p, 3]
        area = 0.5 * ((cx[c3] - cx[c0]) * (cy[c2] - cy[c1]) - (cy[c3] - cy[c0]) * (cx[c2] - cx[c1]))
        lens = 0.0
        for k in range(4):
            sk = edge_len[pore_edge[p, k]]
            t = two_a - sk
            lens += (four_a + sk) * (t * t)
        vc = h * area - sphere + lens_c * lens
        out[p] = max(v0[p] + share[p] * (vc - vc0[p]), floor_v0[p])


#: The cell edges _cell_volume_kdn walks, in its order.
_EDGES = ((0, 1), (1, 3), (3, 2), (2, 0))


def _shared_corners(index, sign, offset):
    """The distinct corners of :func:`corner_map`'s (index, sign, offset) and the
    distinct edges between them: (corner index, sign, offset) each (Nc, 2), the
    edges' corner pairs (Ne, 2), and per pore its four corners and its four edges
    (in :data:`_EDGES` order), (Np, 4) each."""
    n = index.shape[2]
    key = np.concatenate(
        [np.stack([index[k, 0], index[k, 1], sign[k, 0], sign[k, 1], offset[k, 0], offset[k, 1]],
                  axis=1) for k in range(4)]
    ).astype(float)  # fmt: skip  # (4 Np, 6): indices < 2^53 are exact as floats
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    pore_corner = np.ascontiguousarray(inv.reshape(4, n).T, dtype=np.int64)
    ends = np.stack([pore_corner[:, [i, j]] for i, j in _EDGES], axis=1).reshape(-1, 2)
    edges, e_inv = np.unique(np.sort(ends, axis=1), axis=0, return_inverse=True)
    return (
        np.ascontiguousarray(uniq[:, :2], dtype=np.int64),
        np.ascontiguousarray(uniq[:, 2:4]),
        np.ascontiguousarray(uniq[:, 4:6]),
        np.ascontiguousarray(edges, dtype=np.int64),
        pore_corner,
        np.ascontiguousarray(e_inv.reshape(n, 4), dtype=np.int64),
    )


def moving_volume_rule(
    initial_positions: ArrayLike,
    pore_particles: NDArray[np.int64],
    initial_volume: ArrayLike,
    share: ArrayLike,
    grain_radius: float,
    mirrors: Sequence[Mirror] = (),
    floor_fraction: float = MIN_VOLUME_FRACTION,
) -> Callable[[FloatArray], FloatArray]:
    """:func:`moving_pore_volumes` as a function of the positions x (Nq, 2) m alone →
    (Np,) m³, compiled, bit for bit; Vc(x0), the corners and edges taken once (build
    once per network)."""
    a = float(grain_radius)
    index, sign, offset = corner_map(pore_particles, mirrors)
    vc0 = lattice_cell_volume(mirrored_corners(initial_positions, pore_particles, mirrors), a)
    v0 = np.ascontiguousarray(initial_volume, dtype=float)
    sh = np.ascontiguousarray(np.broadcast_to(np.asarray(share, dtype=float), v0.shape))
    floor_v0 = floor_fraction * v0
    sphere = (4.0 / 3.0) * np.pi * a**3
    geometry = _shared_corners(index, sign, offset)
    n_corners, n_edges = geometry[0].shape[0], geometry[3].shape[0]

    def rule(x: FloatArray) -> FloatArray:
        out = np.empty(v0.size)
        cx, cy, edge_len = np.empty(n_corners), np.empty(n_corners), np.empty(n_edges)
        flat = np.ascontiguousarray(x, dtype=float).ravel()
        _moving_volumes_into(
            flat, *geometry, a, sphere, v0, sh, vc0, floor_v0, cx, cy, edge_len, out
        )
        return out

    return rule
