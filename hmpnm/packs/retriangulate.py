"""The cells of a pack at its grains' current positions, and when to rebuild them
(issue 22, MODEL.md §12).

:func:`current_cells` triangulates the moved centres by the pack's own rule:
the regular triangulation with the boundary slivers peeled on a random pack (as
:func:`~hmpnm.packs.random.random_pack_cells`), Delaunay on a hexagonal one (as
:func:`~hmpnm.packs.hexagonal.hexagonal_pack`).  The square lattice's cells are
its squares, each a cocircular pair of Delaunay triangles: a square stays a cell
while it is convex and the union of two triangles of the Delaunay triangulation
of the current centres (either diagonal).  Where grains moved so far that some
squares no longer are (a lattice edge flipped, a square folded), the cells are
the squares that still hold, in the lattice's order, then the Delaunay triangles
of the rest, in their canonical order (:func:`square_cells`): the lattice's
network becomes a pack-derived one of squares and triangles (§12's rules), and
turns back into the lattice when every square holds again.  On unchanged
positions every pack gives back its generator's cells exactly.

On the quarter domain the lattice's top and right pore rows are halved by mirror
lines through their centres; a new cell of a rebuilt lattice takes the fraction
of its area below and left of those lines as its share, a new throat the
fraction of its grain pair's edge (:func:`mirror_shares`, on the unchanged
lattice its ½ and ¼ to round-off).

:func:`rebuild_reason` is the trigger: the cells at the current positions
differ from the network's (a cell inverted, an edge no longer regular — one
flip changes the set), or some cell's area changed by more than a stated
strain since the last rebuild (as YADE's PFV re-triangulates on a volumetric
strain threshold).
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import CaseError
from .cells import Cells, cells_from_triangles
from .geometry import polygon_areas
from .pack import Pack
from .triangulation import boundary_slivers, triangulate

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The least share of a rebuilt lattice's cell or throat: a cell wholly beyond a mirror
#: line (a grain pushed across it) keeps 1 % of its volume and conductance, so that no
#: pore is empty and no throat shut by geometry alone.
MIN_SHARE = 0.01


def current_cells(pack: Pack, positions: ArrayLike, lattice_cells: Cells | None = None) -> Cells:
    """The pore cells of ``pack`` with its grains at ``positions`` (N, 2), m.

    On a square pack: :func:`square_cells` against ``lattice_cells`` (default: the
    lattice's squares, from ``pack.lattice_n``)."""
    x = np.asarray(positions, dtype=float)
    if x.shape != pack.positions.shape:
        raise CaseError(f"positions: expected shape {pack.positions.shape}, got {x.shape}")
    if pack.kind == "random":
        tri = triangulate(x, pack.radii, weighted=True).triangles
        return cells_from_triangles(tri[~boundary_slivers(x, tri, radii=pack.radii)])
    if pack.kind != "square":
        return cells_from_triangles(triangulate(x).triangles)
    if lattice_cells is None or lattice_cells.grains.size != 4 * lattice_cells.n_pores:
        if pack.lattice_n is None:
            raise CaseError("current_cells: a square pack needs its lattice size")
        lattice_cells = lattice_squares(pack.lattice_n)
    return square_cells(x, lattice_cells)


@cache
def lattice_squares(n: int) -> Cells:
    """The n × n square lattice's cells (:func:`~hmpnm.packs.square.square_pack`'s)."""
    from .square import square_pack

    return square_pack(n, 1.0, 1.0, "quarter")[1]


def square_cells(x: FloatArray, lattice: Cells) -> Cells:
    """The cells of a square lattice's grains at ``x`` (N, 2), m: ``lattice`` itself
    where every square holds (:func:`squares_hold`), else the squares that hold (the
    lattice's order) followed by the Delaunay triangles of the rest (canonical order)."""
    tri = triangulate(x).triangles
    if squares_hold(x, tri, lattice):
        return lattice
    sq = lattice.grains.reshape(-1, 4)
    row = {tuple(sorted(t)): k for k, t in enumerate(tri.tolist())}
    used = np.zeros(len(tri), dtype=bool)
    rings: list[list[int]] = []
    for k, (a, b, c, d) in enumerate(sq.tolist()):
        if not _convex(x[sq[k]]):
            continue
        for one, two in (((a, b, c), (a, c, d)), ((a, b, d), (b, c, d))):
            i, j = row.get(tuple(sorted(one))), row.get(tuple(sorted(two)))
            if i is not None and j is not None:
                used[[i, j]] = True
                rings.append([a, b, c, d])
                break
    rings += tri[~used].tolist()
    return cells_from_rings(rings)


def _convex(p: FloatArray) -> bool:
    """Whether the ring ``p`` (k, 2) turns left at every corner (strictly)."""
    e = np.roll(p, -1, axis=0) - p
    f = np.roll(e, 1, axis=0)
    return bool(np.all(f[:, 0] * e[:, 1] - f[:, 1] * e[:, 0] > 0.0))


def cells_from_rings(rings: list[list[int]]) -> Cells:
    """Cells of counter-clockwise grain rings that tile a region: one pore per ring,
    one throat per edge two rings share (ordered by grain pair, the pore to the left
    of the smaller grain → the larger first, as :func:`cells_from_triangles`)."""
    sizes = np.array([len(r) for r in rings], dtype=np.int64)
    grains = np.array([g for r in rings for g in r], dtype=np.int64)
    indptr = np.r_[0, np.cumsum(sizes)].astype(np.int64)
    owner = np.repeat(np.arange(len(rings), dtype=np.int64), sizes)
    k = np.arange(grains.size)
    start, size = indptr[owner], sizes[owner]
    head = grains[start + (k - start + 1) % size]
    lo, hi = np.minimum(grains, head), np.maximum(grains, head)
    n = int(grains.max()) + 1
    keys, inverse = np.unique(lo * n + hi, return_inverse=True)
    slot = inverse * 2 + (grains > head).astype(np.int64)
    if np.bincount(slot, minlength=2 * len(keys)).max() > 1:
        raise CaseError("cells: two rings on the same side of an edge (overlapping rings)")
    side = np.full(2 * len(keys), -1, dtype=np.int64)
    side[slot] = owner
    side = side.reshape(-1, 2)
    inner = (side >= 0).all(axis=1)
    pairs = np.column_stack([keys // n, keys % n]).astype(np.int64)
    return Cells(indptr=indptr, grains=grains, throat_pores=side[inner], throat_grains=pairs[inner])


def mirror_shares(pack: Pack, cells: Cells, positions: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(pore share (Np,), throat share (Nt,)) of ``cells`` at ``positions`` on a square
    lattice's quarter domain: the fraction of each cell's area, and of each throat's
    grain-pair edge, below and left of the mirror lines through the top row's and
    the right column's pore centres, at least :data:`MIN_SHARE` (a cell that a grain
    moved across a mirror line stays a pore); ones on any other pack or domain."""
    x = np.asarray(positions, dtype=float)
    ones = np.ones(cells.n_pores), np.ones(cells.n_throats)
    if pack.kind != "square" or pack.domain != "quarter" or pack.lattice_n is None:
        return ones
    from .overlap import clip_convex, polygon_area

    x0, y0, x1, y1 = pack.box
    d = (x1 - x0) / pack.lattice_n
    xm, ym = x1 - 0.5 * d, y1 - 0.5 * d
    lo = min(x0, y0) - 10.0 * (x1 - x0)
    keep = np.array([[lo, lo], [xm, lo], [xm, ym], [lo, ym]])
    pore = np.empty(cells.n_pores)
    for k in range(cells.n_pores):
        ring = x[cells.grains[cells.indptr[k] : cells.indptr[k + 1]]]
        pore[k] = polygon_area(clip_convex(ring, keep)) / polygon_area(ring)
    a, b = x[cells.throat_grains[:, 0]], x[cells.throat_grains[:, 1]]
    t_in = np.ones(cells.n_throats)
    t_out = np.zeros(cells.n_throats)
    for axis, m in ((0, xm), (1, ym)):
        u, v = a[:, axis], b[:, axis]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(u != v, (m - u) / (v - u), np.inf)
        # the part of the edge on the kept side of this line is [0, t] or [t, 1]
        t_in = np.where(u > m, np.minimum(t_in, np.where(v > m, 0.0, 1.0)), t_in)
        t_in = np.where((u <= m) & (v > m), np.minimum(t_in, t), t_in)
        t_out = np.where((u > m) & (v <= m), np.maximum(t_out, t), t_out)
        t_out = np.where((u > m) & (v > m), 1.0, t_out)
    throat = np.clip(t_in - t_out, 0.0, 1.0)
    return np.maximum(pore, MIN_SHARE), np.maximum(throat, MIN_SHARE)


def volume_scale(pack: Pack) -> float:
    """The factor of a rebuilt cell's void volume (§12's rule at the current positions):
    on the square lattice the paper's pore volume (8 − 4π/3)a³ over the rule's volume
    of an unstrained square of the pack's spacing d, so that new cells are measured
    as the lattice's and a square rebuilt where it was gets its volume back; 1 on
    any other pack."""
    if pack.kind != "square" or pack.lattice_n is None:
        return 1.0
    from ..physics.pore import pore_volume
    from .geometry import cell_volumes

    a = float(pack.radii[0])
    d = (pack.box[2] - pack.box[0]) / pack.lattice_n
    corners = np.array([[0.0, 0.0], [d, 0.0], [d, d], [0.0, d]])
    one = cells_from_rings([[0, 1, 2, 3]])
    return pore_volume(a) / float(cell_volumes(corners, np.full(4, a), one, pack.thickness_m)[0])


def rebuilt_volumes(pack: Pack, cells: Cells, positions: ArrayLike) -> FloatArray:
    """Void volumes of rebuilt cells at ``positions``, m³: §12's rule
    (:func:`~hmpnm.packs.geometry.cell_volumes`) times :func:`volume_scale`, at least
    ``MIN_VOLUME_FRACTION`` of the cells' mean.  The rule is exact while no grain
    reaches an edge it is not on; a sliver cell (a grain folding a lattice square
    across its diagonal, three grains nearly in line) has less void than the
    wedges it subtracts and would come out empty or negative."""
    from ..physics.pore import MIN_VOLUME_FRACTION
    from .geometry import cell_volumes

    x = np.asarray(positions, dtype=float)
    v = cell_volumes(x, pack.radii, cells, pack.thickness_m) * volume_scale(pack)
    floor = MIN_VOLUME_FRACTION * float(np.mean(np.maximum(v, 0.0)))
    return np.maximum(v, floor)


def lattice_arrays(cells: Cells, n: int) -> tuple[IntArray | None, IntArray | None]:
    """The lattice network's throat axes and pore corner grains (lower-left,
    lower-right, upper-left, upper-right) where ``cells`` are the n × n lattice's
    squares, else (None, None): a network of squares and triangles is no lattice."""
    if not same_cells(cells, lattice_squares(n)):
        return None, None
    nh, g = n * (n - 1), cells.grains
    corners = np.column_stack([g[0::4], g[1::4], g[3::4], g[2::4]]).astype(np.int64)
    axis = np.r_[np.ones(nh, dtype=np.int64), np.zeros(cells.n_throats - nh, dtype=np.int64)]
    return axis, corners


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
    if pack.kind == "square" and cells.grains.size == 4 * cells.n_pores:
        if not squares_hold(x, triangulate(x).triangles, cells):
            return "triangulation"
    elif not same_cells(current_cells(pack, x), cells):
        return "triangulation"
    if strain is not None:
        a0 = polygon_areas(np.asarray(reference, dtype=float), cells)
        if float(np.max(np.abs(polygon_areas(x, cells) / a0 - 1.0))) > strain:
            return "strain"
    return None
