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


def boundary_corners(cells: Cells) -> NDArray[np.bool_]:
    """(len(grains),) True where the edge leaving a corner bounds one pore only (the
    network's outer boundary)."""
    a = cells.grains
    b = cells.grains[cells.next_corner]
    n = int(a.max()) + 1 if a.size else 1
    key = np.minimum(a, b) * n + np.maximum(a, b)
    _, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    return counts[inverse] == 1


def cells_from_triangles(triangles: IntArray) -> Cells:
    """Cells of a triangulation ((Nc, 3) counter-clockwise grain triples): one pore per
    triangle, one throat per edge two triangles share, ordered by grain pair."""
    from .triangulation import cell_edges

    tri = np.asarray(triangles, dtype=np.int64)
    e = cell_edges(tri)
    inner = (e.cells >= 0).all(axis=1)
    return Cells(
        indptr=np.arange(0, 3 * tri.shape[0] + 1, 3, dtype=np.int64),
        grains=tri.ravel().copy(),
        throat_pores=e.cells[inner],
        throat_grains=e.edges[inner],
    )
