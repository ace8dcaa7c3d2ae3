"""Supernodal numeric Cholesky on the fixed pattern of :mod:`hmpnm.flow._cholesky`.

A fundamental supernode is a run of columns f..l of L where each column's
parent is the next one and their patterns nest (column j's rows are j and
column j+1's rows), so the run is a dense trapezoid with one row list R.  The
factor keeps the CSC layout of ``_cholesky`` (column j at lx[lp[j]:lp[j+1]],
rows R[j−f:]), so every triangular solve is unchanged; only the numeric
factorization differs: each target supernode J takes the update of every
descendant supernode K as dense dot products over K's columns (one
scattered write per entry, not one per entry and column of K), then is
factorized densely in place.  The left-looking column kernel
(``_cholesky._numeric_left``) is the oracle: same pattern, same matrix, the
same factor to round-off.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel

IntArray = NDArray[np.int64]


class Supernodes(NamedTuple):
    """The supernodal partition of L and the update list of each supernode."""

    sn_ptr: IntArray  # supernode J is columns sn_ptr[J]:sn_ptr[J+1]
    up_ptr: IntArray  # J's updates are up_ptr[J]:up_ptr[J+1] of the three below
    up_k: IntArray  # the updating (descendant) supernode K
    up_a: IntArray  # K's row positions a:b (in its row list) fall in J's columns
    up_b: IntArray
    tmp_size: int  # scratch floats the numeric kernel needs


def supernodes(lp: IntArray, li: IntArray, parent: IntArray) -> Supernodes:
    """Fundamental supernodes of L (pattern lp, li; elimination tree ``parent``)
    and, for each, the descendant supernodes whose rows reach its columns."""
    n = lp.size - 1
    count = np.diff(lp)
    cont = (parent[:-1] == np.arange(1, n)) & (count[1:] == count[:-1] - 1)
    sn_ptr = np.r_[np.flatnonzero(np.r_[True, ~cont]), n].astype(np.int64)
    nsn = sn_ptr.size - 1
    sn_of = np.repeat(np.arange(nsn, dtype=np.int64), np.diff(sn_ptr))
    first = sn_ptr[:-1]
    ncols = np.diff(sn_ptr)
    nrows = count[first]
    # Rows of each supernode below its own columns, with their positions.
    below = nrows - ncols
    k_of = np.repeat(np.arange(nsn, dtype=np.int64), below)
    start = np.cumsum(below) - below
    pos = np.arange(below.sum(), dtype=np.int64) - np.repeat(start, below) + np.repeat(ncols, below)
    rows = li[np.repeat(lp[first], below) + pos]
    target = sn_of[rows]
    if rows.size == 0:  # a diagonal matrix: no supernode updates another
        none = np.zeros(0, dtype=np.int64)
        return Supernodes(sn_ptr, np.zeros(nsn + 1, dtype=np.int64), none, none, none, 1)
    # One update per (K, J) run: rows are sorted, so each J is one contiguous run.
    new = np.r_[True, (k_of[1:] != k_of[:-1]) | (target[1:] != target[:-1])]
    heads = np.flatnonzero(new)
    ends = np.r_[heads[1:], rows.size]
    up_k, up_j = k_of[heads], target[heads]
    up_a, up_b = pos[heads], pos[ends - 1] + 1
    order = np.lexsort((up_k, up_j))
    up_k, up_j, up_a, up_b = up_k[order], up_j[order], up_a[order], up_b[order]
    up_ptr = np.r_[0, np.cumsum(np.bincount(up_j, minlength=nsn))].astype(np.int64)
    tmp = int(np.max((nrows[up_k] - up_a) * ncols[up_k])) if up_k.size else 1
    return Supernodes(sn_ptr, up_ptr, up_k, up_a, up_b, max(tmp, 1))


@kernel
def numeric_super(
    lo_p, lo_i, lo_x, lp, li, sn_ptr, up_ptr, up_k, up_a, up_b, lx, relmap, tmp
):  # pragma: no cover - compiled
    """Supernodal left-looking Cholesky of the matrix whose lower triangle (CSC,
    permuted order) is lo_p/lo_i/lo_x, into lx on the pattern lp/li.

    relmap (n ints) and tmp (Supernodes.tmp_size floats) are scratch.  Returns
    False if a pivot is not positive."""
    nsn = sn_ptr.size - 1
    for J in range(nsn):
        f = sn_ptr[J]
        nc = sn_ptr[J + 1] - f
        r0 = lp[f]
        m = lp[f + 1] - r0
        for i in range(m):
            relmap[li[r0 + i]] = i
        for c in range(nc):
            j = f + c
            base = lp[j] - c
            for p in range(lp[j], lp[j + 1]):
                lx[p] = 0.0
            for p in range(lo_p[j], lo_p[j + 1]):
                lx[base + relmap[lo_i[p]]] += lo_x[p]
        for u in range(up_ptr[J], up_ptr[J + 1]):
            fk = sn_ptr[up_k[u]]
            nck = sn_ptr[up_k[u] + 1] - fk
            a = up_a[u]
            w = up_b[u] - a
            rk0 = lp[fk] + a
            h = lp[fk + 1] - rk0
            if nck == 1:
                p0 = lp[fk] + a
                for pp in range(w):
                    col = li[rk0 + pp] - f
                    basej = lp[f + col] - col
                    s = lx[p0 + pp]
                    for i in range(pp, h):
                        lx[basej + relmap[li[rk0 + i]]] -= lx[p0 + i] * s
                continue
            # K's rows a: as a row-major block, so each update is a contiguous dot.
            for kk in range(nck):
                basek = lp[fk + kk] - kk + a
                for i in range(h):
                    tmp[i * nck + kk] = lx[basek + i]
            for pp in range(w):
                col = li[rk0 + pp] - f
                basej = lp[f + col] - col
                op = pp * nck
                for i in range(pp, h):
                    oi = i * nck
                    acc = 0.0
                    for kk in range(nck):
                        acc += tmp[oi + kk] * tmp[op + kk]
                    lx[basej + relmap[li[rk0 + i]]] -= acc
        # The dense trapezoid of J, in place.
        for c in range(nc):
            bj = lp[f + c] - c
            for c2 in range(c):
                b2 = lp[f + c2] - c2
                s = lx[b2 + c]
                if s != 0.0:
                    for i in range(c, m):
                        lx[bj + i] -= lx[b2 + i] * s
            d = lx[bj + c]
            if d <= 0.0:
                return False
            piv = np.sqrt(d)
            lx[bj + c] = piv
            for i in range(c + 1, m):
                lx[bj + i] /= piv
    return True
