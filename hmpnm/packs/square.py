"""The paper's pack: an (n + 1) × (n + 1) square lattice of equal grains (MODEL.md §1, §4).

Grain ``(I, J)``, ``0 ≤ I, J ≤ n``, has index ``J·(n + 1) + I`` at ``(I d, J d)``;
pore ``(i, j)`` is the square cell with lower-left grain ``(i, j)``, index
``j·n + i`` (the lattice's cells are not split into triangles); throats: first
the horizontal ones ``(i, j)–(i+1, j)`` (index ``j·(n − 1) + i``, flanked by the
grains stacked on the edge the two cells share), then the vertical ones.
"""

from __future__ import annotations

import numpy as np

from .cells import Cells
from .pack import BOTTOM, LEFT, RIGHT, TOP, Pack, frozen_info


def square_pack(n: int, radius: float, spacing: float, domain: str) -> tuple[Pack, Cells]:
    """The square lattice of spacing d (m) and grain radius a (m), and its cells."""
    d, a, m = float(spacing), float(radius), n + 1
    gi, gj = np.meshgrid(np.arange(m), np.arange(m))
    positions = np.column_stack([gi.ravel() * d, gj.ravel() * d]).astype(float)
    gidx = np.arange(m * m).reshape(m, m)  # gidx[J, I]
    walls = np.zeros(m * m, dtype=np.int64)
    walls[gidx[:, 0]] |= LEFT
    walls[gidx[:, m - 1]] |= RIGHT
    walls[gidx[0, :]] |= BOTTOM
    walls[gidx[m - 1, :]] |= TOP

    ii, jj = np.meshgrid(np.arange(n), np.arange(n))
    pi_, pj_ = ii.ravel(), jj.ravel()
    ll, lr = gidx[pj_, pi_], gidx[pj_, pi_ + 1]
    ul, ur = gidx[pj_ + 1, pi_], gidx[pj_ + 1, pi_ + 1]
    ring = np.column_stack([ll, lr, ur, ul]).astype(np.int64)  # counter-clockwise

    idx = np.arange(n * n).reshape(n, n)  # idx[j, i]
    h_left, h_right = idx[:, :-1].ravel(), idx[:, 1:].ravel()
    v_low, v_up = idx[:-1, :].ravel(), idx[1:, :].ravel()
    hi, hj = h_left % n, h_left // n
    vi, vj = v_low % n, v_low // n
    h_pair = np.column_stack([gidx[hj, hi + 1], gidx[hj + 1, hi + 1]])
    v_pair = np.column_stack([gidx[vj + 1, vi], gidx[vj + 1, vi + 1]])
    cells = Cells(
        indptr=np.arange(0, 4 * n * n + 1, 4, dtype=np.int64),
        grains=ring.ravel(),
        throat_pores=np.column_stack([np.r_[h_left, v_low], np.r_[h_right, v_up]]).astype(np.int64),
        throat_grains=np.vstack([h_pair, v_pair]).astype(np.int64),
    )
    pack = Pack(
        kind="square",
        domain=domain,
        positions=positions,
        radii=np.full(m * m, a),
        walls=walls,
        thickness_m=2.0 * a,
        box=(0.0, 0.0, n * d, n * d),
        lattice_n=n,
        info=frozen_info(packing_fraction=np.pi * a**2 / d**2, coordination=4.0, rattlers=0),
    )
    return pack, cells
