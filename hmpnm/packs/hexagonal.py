"""A hexagonal (triangular) pack of equal grains, coordination 6 (MODEL.md §12).

Rows ``J = 0 … rows − 1`` at height ``J·d·√3/2``; even rows hold ``cols`` grains
at ``x = I·d``, odd rows ``cols − 1`` at ``x = (I + ½)·d``, so the box's left
and right sides carry a grain of every row.  Grain index: row by row, left to
right.  Pores are the pack's equilateral triangles.
"""

from __future__ import annotations

import numpy as np

from .cells import Cells, cells_from_triangles
from .pack import BOTTOM, LEFT, RIGHT, TOP, Pack, frozen_info
from .triangulation import triangulate


def hexagonal_pack(
    cols: int, rows: int, radius: float, spacing: float, domain: str
) -> tuple[Pack, Cells]:
    """A hexagonal pack of ``rows`` rows (odd ``rows`` ≥ 3), centre spacing d (m), and
    its triangular cells."""
    a, d = float(radius), float(spacing)
    h = d * np.sqrt(3.0) / 2.0
    xs, ys, walls = [], [], []
    for j in range(rows):
        odd = j % 2
        count = cols - odd
        x = (np.arange(count) + 0.5 * odd) * d
        xs.append(x)
        ys.append(np.full(count, j * h))
        w = np.zeros(count, dtype=np.int64)
        w[0] |= LEFT
        w[-1] |= RIGHT
        if j == 0:
            w |= BOTTOM
        if j == rows - 1:
            w |= TOP
        walls.append(w)
    positions = np.column_stack([np.concatenate(xs), np.concatenate(ys)])
    # A perfect triangular lattice has no four cocircular centres: Delaunay is unique;
    # the 120° triangles of the zigzag sides are pores between wall grains, kept.
    cells = cells_from_triangles(triangulate(positions).triangles)
    nq = positions.shape[0]
    pack = Pack(
        kind="hexagonal",
        domain=domain,
        positions=positions,
        radii=np.full(nq, a),
        walls=np.concatenate(walls),
        thickness_m=2.0 * a,
        box=(0.0, 0.0, float((cols - 1) * d), float((rows - 1) * h)),
        info=frozen_info(
            packing_fraction=float(np.pi * a**2 / (h * d)), coordination=6.0, rattlers=0
        ),
    )
    return pack, cells
