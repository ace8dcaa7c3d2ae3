"""Overlap areas of two sets of convex pore polygons over the same grains (MODEL.md §12).

What the network rebuild hands a pore's invading fluid on with: the cells of the
old triangulation and of the new one, both at the current grain positions, are
convex polygons (triangles, the lattice's squares); each pair's common area is
the Sutherland–Hodgman clip of one by the other (exact for convex polygons, up to
round-off).  shapely is neither installed here nor a dependency: this is numpy.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .cells import Cells

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


def clip_convex(subject: ArrayLike, clip: ArrayLike) -> FloatArray:
    """The polygon ``subject`` (k, 2) cut to the convex, counter-clockwise ``clip``
    (m, 2) (Sutherland–Hodgman); (0, 2) if they do not overlap."""
    pts = _clip([tuple(p) for p in np.asarray(subject, dtype=float).tolist()],
                [tuple(p) for p in np.asarray(clip, dtype=float).tolist()])  # fmt: skip
    return np.array(pts, dtype=float).reshape(-1, 2)


def _clip(out: list, c: list) -> list:
    """Sutherland–Hodgman on lists of (x, y) (plain floats: small polygons, many calls)."""
    for k in range(len(c)):
        if not out:
            break
        ax, ay = c[k]
        bx, by = c[(k + 1) % len(c)]
        ex, ey = bx - ax, by - ay
        side = [ex * (p[1] - ay) - ey * (p[0] - ax) for p in out]  # > 0: left of a → b
        src, out = out, []
        for i, p in enumerate(src):
            sp, sq = side[i], side[i - 1]
            if sp >= 0.0:
                if sq < 0.0:
                    out.append(_cut(src[i - 1], p, sq, sp))
                out.append(p)
            elif sq >= 0.0:
                out.append(_cut(src[i - 1], p, sq, sp))
    return out


def _cut(q, p, sq, sp):
    t = sq / (sq - sp)
    return (q[0] + t * (p[0] - q[0]), q[1] + t * (p[1] - q[1]))


def _area(p: list) -> float:
    """Signed shoelace area of a list of (x, y)."""
    acc = 0.0
    for i in range(len(p)):
        x0, y0 = p[i - 1]
        x1, y1 = p[i]
        acc += x0 * y1 - x1 * y0
    return 0.5 * acc


def polygon_area(poly: ArrayLike) -> float:
    """Signed area (positive counter-clockwise) of a polygon (k, 2)."""
    p = np.asarray(poly, dtype=float).reshape(-1, 2)
    return 0.0 if len(p) < 3 else _area([tuple(q) for q in p.tolist()])


def _rings(positions: FloatArray, cells: Cells) -> list[list]:
    """Every cell's polygon at ``positions``, made counter-clockwise (an inverted
    cell — grains that crossed — is taken as the region it covers now)."""
    out = []
    for k in range(cells.n_pores):
        ring = [tuple(p) for p in positions[cells.grains[cells.indptr[k] : cells.indptr[k + 1]]]]
        out.append(ring[::-1] if _area(ring) < 0.0 else ring)
    return out


#: Common areas below this fraction of the smaller cell are the round-off of two
#: cells that only touch (a shared edge or corner) and are left out.
TOUCH = 1e-12


def overlap_areas(
    positions: ArrayLike, old: Cells, new: Cells
) -> tuple[IntArray, IntArray, FloatArray]:
    """The pairs (old pore, new pore) whose polygons at ``positions`` (N, 2) overlap,
    and each pair's common area: (i_old, j_new, area), m², pairs that only touch
    (:data:`TOUCH`) left out; in (old, new) order."""
    x = np.asarray(positions, dtype=float)
    ra, rb = _rings(x, old), _rings(x, new)
    area_a = np.array([_area(r) for r in ra])
    area_b = np.array([_area(r) for r in rb])
    lo_a, hi_a = _bounds(x, old)
    lo_b, hi_b = _bounds(x, new)
    ii, jj, aa = [], [], []
    # Candidates by bounding box, the new cells sorted along x.
    order = np.argsort(lo_b[:, 0], kind="stable")
    start = lo_b[order, 0]
    for i in range(len(ra)):
        upto = np.searchsorted(start, hi_a[i, 0], side="right")
        cand = order[:upto]
        cand = cand[
            (hi_b[cand, 0] >= lo_a[i, 0])
            & (hi_b[cand, 1] >= lo_a[i, 1])
            & (lo_b[cand, 1] <= hi_a[i, 1])
        ]
        for j in np.sort(cand):
            area = _area(_clip(ra[i], rb[j]))
            if area > TOUCH * min(area_a[i], area_b[j]):
                ii.append(i)
                jj.append(int(j))
                aa.append(area)
    return (
        np.array(ii, dtype=np.int64),
        np.array(jj, dtype=np.int64),
        np.array(aa, dtype=float),
    )


def _bounds(x: FloatArray, cells: Cells) -> tuple[FloatArray, FloatArray]:
    """Each cell's bounding box (lower, upper corners), (Np, 2) each."""
    p = x[cells.grains]
    pore = cells.corner_pore
    lo = np.full((cells.n_pores, 2), np.inf)
    hi = np.full((cells.n_pores, 2), -np.inf)
    np.minimum.at(lo, pore, p)
    np.maximum.at(hi, pore, p)
    return lo, hi
