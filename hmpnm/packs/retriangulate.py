"""The cells of a pack at its grains' current positions, and when to rebuild them
(issue 22, MODEL.md §12).

:func:`current_cells` triangulates the moved centres by the pack's own rule:
the regular triangulation with the boundary slivers peeled on a random pack (as
:func:`~hmpnm.packs.random.random_pack_cells`), Delaunay on a hexagonal one (as
:func:`~hmpnm.packs.hexagonal.hexagonal_pack`).  The square lattice's cells are
its squares, each a cocircular pair of Delaunay triangles: they stay the cells
while every square is still convex and the union of two triangles of the Delaunay
triangulation of the current centres (either diagonal; the squares' order is
the lattice's), and a lattice whose squares are no longer its triangulation's
cells has no cells of this kind — a network of squares and triangles is not
built (:class:`~hmpnm.errors.CaseError`).  On unchanged positions every pack
gives back its generator's cells exactly.

:func:`rebuild_reason` is the trigger: the cells at the current positions
differ from the network's (a cell inverted, an edge no longer regular — one
flip changes the set), or some cell's area changed by more than a stated
strain since the last rebuild (as YADE's PFV re-triangulates on a volumetric
strain threshold).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import CaseError
from .cells import Cells, cells_from_triangles
from .geometry import polygon_areas
from .pack import Pack
from .triangulation import boundary_slivers, triangulate

FloatArray = NDArray[np.float64]


def current_cells(pack: Pack, positions: ArrayLike, lattice_cells: Cells | None = None) -> Cells:
    """The pore cells of ``pack`` with its grains at ``positions`` (N, 2), m.

    ``lattice_cells``: the square lattice's cells (the squares to keep); required
    on a square pack.  Raises CaseError where a square lattice's squares are no
    longer the cells of the Delaunay triangulation of ``positions``."""
    x = np.asarray(positions, dtype=float)
    if x.shape != pack.positions.shape:
        raise CaseError(f"positions: expected shape {pack.positions.shape}, got {x.shape}")
    if pack.kind == "random":
        tri = triangulate(x, pack.radii, weighted=True).triangles
        return cells_from_triangles(tri[~boundary_slivers(x, tri, radii=pack.radii)])
    tri = triangulate(x).triangles
    if pack.kind != "square":
        return cells_from_triangles(tri)
    if lattice_cells is None:
        raise CaseError("current_cells: a square pack needs its lattice cells")
    if not squares_hold(x, tri, lattice_cells):
        raise CaseError(
            "the square lattice's grains moved so that its squares are no longer the cells "
            "of their triangulation: rebuilding a lattice into squares and triangles is not "
            "built (run the case on a random or hexagonal pack to follow the grains)"
        )
    return lattice_cells


def squares_hold(x: FloatArray, triangles: NDArray[np.int64], cells: Cells) -> bool:
    """Whether every square of ``cells`` (4 corners each) is convex at ``x`` and the
    union of two of ``triangles`` (either diagonal), and no triangle lies outside
    the squares."""
    sq = cells.grains.reshape(-1, 4)
    e = x[np.roll(sq, -1, axis=1)] - x[sq]  # each corner's outgoing edge
    f = np.roll(e, 1, axis=1)  # its incoming edge
    if np.any(f[..., 0] * e[..., 1] - f[..., 1] * e[..., 0] <= 0.0):
        return False
    have = {tuple(sorted(t)) for t in np.asarray(triangles).tolist()}
    if len(have) != 2 * len(sq):
        return False
    for a, b, c, d in sq.tolist():
        one = {tuple(sorted((a, b, c))), tuple(sorted((a, c, d)))}
        other = {tuple(sorted((a, b, d))), tuple(sorted((b, c, d)))}
        if not (one <= have or other <= have):
            return False
    return True


def same_cells(a: Cells, b: Cells) -> bool:
    """Whether two cell sets are the same polygons and throats in the same order."""
    return all(
        np.array_equal(getattr(a, f), getattr(b, f))
        for f in ("indptr", "grains", "throat_pores", "throat_grains")
    )


def rebuild_reason(
    pack: Pack,
    cells: Cells,
    reference: ArrayLike,
    positions: ArrayLike,
    *,
    strain: float | None = None,
) -> str | None:
    """Why the network of ``cells`` (built with its grains at ``reference``) should
    be rebuilt with its grains at ``positions``, or None.

    "triangulation": the cells at ``positions`` are not ``cells`` (an inverted
    cell, a flipped edge, a grain hidden or uncovered; on the lattice a square
    that is no longer convex or two Delaunay triangles); "strain": some cell's area changed
    by more than ``strain`` (relative) since ``reference`` (None: never)."""
    x = np.asarray(positions, dtype=float)
    if np.any(polygon_areas(x, cells) <= 0.0):
        return "triangulation"
    if pack.kind == "square":
        if not squares_hold(x, triangulate(x).triangles, cells):
            return "triangulation"
    elif not same_cells(current_cells(pack, x), cells):
        return "triangulation"
    if strain is not None:
        a0 = polygon_areas(np.asarray(reference, dtype=float), cells)
        if float(np.max(np.abs(polygon_areas(x, cells) / a0 - 1.0))) > strain:
            return "strain"
    return None
