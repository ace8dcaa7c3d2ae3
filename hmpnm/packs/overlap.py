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
    out = [tuple(p) for p in np.asarray(subject, dtype=float)]
    c = np.asarray(clip, dtype=float)
    for k in range(len(c)):
        if not out:
            break
        ax, ay = c[k]
        bx, by = c[(k + 1) % len(c)]
        ex, ey = bx - ax, by - ay

        def side(p, ax=ax, ay=ay, ex=ex, ey=ey):
            return ex * (p[1] - ay) - ey * (p[0] - ax)  # > 0: inside (left of a → b)

        src, out = out, []
        for i, p in enumerate(src):
            q = src[i - 1]
            sp, sq = side(p), side(q)
            if sp >= 0.0:
                if sq < 0.0:
                    out.append(_cut(q, p, sq, sp))
                out.append(p)
            elif sq >= 0.0:
                out.append(_cut(q, p, sq, sp))
    return np.array(out, dtype=float).reshape(-1, 2)


def _cut(q, p, sq, sp):
    t = sq / (sq - sp)
    return (q[0] + t * (p[0] - q[0]), q[1] + t * (p[1] - q[1]))


def polygon_area(poly: ArrayLike) -> float:
    """Signed area (positive counter-clockwise) of a polygon (k, 2)."""
    p = np.asarray(poly, dtype=float).reshape(-1, 2)
    if len(p) < 3:
        return 0.0
    q = np.roll(p, -1, axis=0)
    return 0.5 * float(np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))


def _rings(positions: FloatArray, cells: Cells) -> list[FloatArray]:
    """Every cell's polygon at ``positions``, made counter-clockwise (an inverted
    cell — grains that crossed — is taken as the region it covers now)."""
    out = []
    for k in range(cells.n_pores):
        ring = positions[cells.grains[cells.indptr[k] : cells.indptr[k + 1]]]
        out.append(ring[::-1] if polygon_area(ring) < 0.0 else ring)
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
    area_a = np.array([polygon_area(r) for r in ra])
    area_b = np.array([polygon_area(r) for r in rb])
    lo_a = np.array([r.min(axis=0) for r in ra])
    hi_a = np.array([r.max(axis=0) for r in ra])
    lo_b = np.array([r.min(axis=0) for r in rb])
    hi_b = np.array([r.max(axis=0) for r in rb])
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
            area = polygon_area(clip_convex(ra[i], rb[j]))
            if area > TOUCH * min(area_a[i], area_b[j]):
                ii.append(i)
                jj.append(int(j))
                aa.append(area)
    return (
        np.array(ii, dtype=np.int64),
        np.array(jj, dtype=np.int64),
        np.array(aa, dtype=float),
    )
