"""Pores and throats as cells of a pack: polygons of grain centres and their shared
edges (MODEL.md §12)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

IntArray = NDArray[np.int64]


@dataclass(frozen=True, kw_only=True, eq=False)
class Cells:
    """The pore polygons of a pack and the throats between them (grain indices)."""

    indptr: IntArray
    """(Np + 1,) pore k's corners are ``grains[indptr[k]:indptr[k + 1]]``."""
    grains: IntArray
    """The corner grains of every pore, counter-clockwise."""
    throat_pores: IntArray
    """(Nt, 2) the two pores a throat joins."""
    throat_grains: IntArray
    """(Nt, 2) the grain pair flanking the throat: the edge both pores share."""

    @property
    def n_pores(self) -> int:
        return self.indptr.size - 1

    @property
    def n_throats(self) -> int:
        return self.throat_pores.shape[0]

    @property
    def corner_pore(self) -> IntArray:
        """(len(grains),) the pore of every corner."""
        return np.repeat(np.arange(self.n_pores), np.diff(self.indptr))

    @property
    def next_corner(self) -> IntArray:
        """(len(grains),) index (into ``grains``) of each corner's counter-clockwise successor."""
        k = np.arange(self.grains.size)
        start = np.repeat(self.indptr[:-1], np.diff(self.indptr))
        size = np.repeat(np.diff(self.indptr), np.diff(self.indptr))
        return start + (k - start + 1) % size

    @property
    def prev_corner(self) -> IntArray:
        """(len(grains),) index (into ``grains``) of each corner's clockwise predecessor."""
        k = np.arange(self.grains.size)
        start = np.repeat(self.indptr[:-1], np.diff(self.indptr))
        size = np.repeat(np.diff(self.indptr), np.diff(self.indptr))
        return start + (k - start - 1) % size


def cells_from_triangles(triangles: IntArray) -> Cells:
    """Cells of a triangulation ((Nc, 3) counter-clockwise grain triples): one pore per
    triangle, one throat per edge two triangles share, ordered by grain pair."""
    tri = np.asarray(triangles, dtype=np.int64)
    nc = tri.shape[0]
    a = tri.ravel()
    b = np.roll(tri, -1, axis=1).ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    owner = np.repeat(np.arange(nc, dtype=np.int64), 3)
    order = np.lexsort((owner, hi, lo))
    lo, hi, owner = lo[order], hi[order], owner[order]
    same = (lo[1:] == lo[:-1]) & (hi[1:] == hi[:-1])
    k = np.flatnonzero(same)
    throat_pores = np.column_stack([owner[k], owner[k + 1]])
    throat_grains = np.column_stack([lo[k], hi[k]])
    return Cells(
        indptr=np.arange(0, 3 * nc + 1, 3, dtype=np.int64),
        grains=a.copy(),
        throat_pores=throat_pores,
        throat_grains=throat_grains,
    )
