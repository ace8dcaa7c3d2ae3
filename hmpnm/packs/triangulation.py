"""The pores of a disk pack: the triangulation of its grain centres (MODEL.md §12).

Delaunay for equal radii, the regular (power, radius-weighted) triangulation for
polydisperse packs, as YADE's PFV takes from CGAL's ``Regular_triangulation``
(weights a_i²).  Both come from Qhull through scipy:

- Delaunay: ``scipy.spatial.Delaunay`` with its default options ``Qbb Qc Qz Q12``
  and ``Qt``;
- regular: the lower convex hull (``scipy.spatial.ConvexHull``, options ``Qc``
  and ``Qt``) of the centres lifted to z_i = |x_i|² − a_i², whose projected
  facets are the triangles whose power circle no other grain enters.

Neither uses a joggle (``QJ``): Qhull draws no random number without it, so the
same arrays give the same triangles run to run; the triangles are then put in a
canonical order (each starting at its least grain index, rows sorted), which also
makes the result independent of Qhull's internal facet order.  Degeneracies:
cocircular (co-power) grains form one merged facet that ``Qt`` splits into
triangles; collinear grains on the hull lift to vertical facets, which are not
cells and are left out; a grain that Qhull finds exactly on a lower facet (a tie:
its power cell is a single point) is kept as a vertex, as CGAL keeps it.

benchmarks/bench_triangulation.py checks the regular triangles (and hidden
grains) against CGAL's ``Regular_triangulation_2`` up to 100 000 grains: the same
sets, at scipy Delaunay's cost, with no dependency beyond scipy.

Lengths in any one unit (m in hmpnm); every function is scale- and
translation-free.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, Delaunay, QhullError

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: A lifted facet is a cell (lower) if its unit outward normal has z below −this.
#: Collinear grains on the hull make vertical facets (z ≈ ±1e-16); a true cell this
#: steep has its power centre ~10⁸ box widths away and a projected area of nothing.
_LOWER_NZ = 1e-9
#: Projected triangles smaller than this (in units of the box width squared) are
#: degenerate (three collinear grains) and dropped.
_MIN_AREA = 1e-15
#: How far (box width squared) a tied grain's lifted point is pushed below its facet
#: so that Qhull makes it a vertex: ~100× Qhull's coplanarity tolerance here.
_TIE_PUSH = 1e-12
_MAX_TIE_ROUNDS = 3


@dataclass(frozen=True, kw_only=True)
class Triangulation:
    """Triangles of grain indices, each counter-clockwise, in canonical order.

    ``triangles`` (Nt, 3) int64; ``hidden`` (N,) bool: grains in no triangle (in a
    regular triangulation a grain whose power cell is empty; in a Delaunay one
    only a centre Qhull cannot tell from another's); ``kind`` says which
    triangulation it is.
    """

    triangles: IntArray
    hidden: BoolArray
    kind: Literal["delaunay", "regular"]


@dataclass(frozen=True, kw_only=True)
class CellEdges:
    """The edges of a triangulation and the cells (triangles) on either side.

    ``edges`` (Ne, 2) int64 grain pairs i < j, rows in lexicographic order;
    ``cells`` (Ne, 2) int64: column 0 the triangle to the left of i → j, column 1
    the one to its right, −1 where there is none (the edge is on the hull).
    """

    edges: IntArray
    cells: IntArray

    @property
    def on_hull(self) -> BoolArray:
        """(Ne,) bool: edges with a cell on one side only (they bound the domain)."""
        return (self.cells < 0).any(axis=1)


def triangulate(
    points: FloatArray, radii: FloatArray | None = None, *, weighted: bool | None = None
) -> Triangulation:
    """Triangulate grain centres ``points`` (N, 2): Delaunay, or regular with radii.

    ``radii`` (N,) in the unit of ``points``; ``weighted`` None means regular
    exactly when radii are given and not all equal (equal weights give the
    Delaunay triangulation anyway).  Raises ValueError on fewer than three grains,
    non-finite or coincident centres, non-positive radii, or collinear centres.
    """
    p = _as_points(points)
    a = None if radii is None else _as_radii(radii, len(p))
    if weighted is None:
        weighted = a is not None and bool(np.ptp(a) > 0.0)
    if weighted and a is None:
        raise ValueError("a regular triangulation needs the grain radii")
    # Centred and scaled to a unit box: the lifted z then stays O(1) whatever the
    # pack's position and unit, which is where Qhull's precision is.
    origin = 0.5 * (p.min(axis=0) + p.max(axis=0))
    width = float(np.ptp(p, axis=0).max())
    xy = (p - origin) / width
    try:
        if weighted:
            assert a is not None
            tri = _lower_hull(xy, (a / width) ** 2)
        else:
            tri = np.asarray(Delaunay(xy).simplices, dtype=np.int64)
    except QhullError as err:
        raise ValueError(f"the grain centres cannot be triangulated (collinear?): {err}") from err
    tri = _canonical(xy, tri)
    hidden = np.ones(len(p), dtype=bool)
    hidden[tri.ravel()] = False
    return Triangulation(triangles=tri, hidden=hidden, kind="regular" if weighted else "delaunay")


def cell_edges(triangles: IntArray) -> CellEdges:
    """Edges of counter-clockwise ``triangles`` (Nt, 3) and the cells beside them.

    Raises ValueError if two triangles lie on the same side of one edge (they
    overlap, or one is clockwise).
    """
    t = np.asarray(triangles, dtype=np.int64)
    if t.ndim != 2 or t.shape[1] != 3:
        raise ValueError(f"triangles must be (Nt, 3), got {t.shape}")
    tail = t.ravel()
    head = t[:, [1, 2, 0]].ravel()
    owner = np.repeat(np.arange(len(t), dtype=np.int64), 3)
    lo, hi = np.minimum(tail, head), np.maximum(tail, head)
    # A counter-clockwise triangle has its interior to the left of each of its
    # directed edges: left of lo → hi when it walks the edge that way.
    side = (tail > head).astype(np.int64)
    n = int(t.max()) + 1 if t.size else 0
    keys, inverse = np.unique(lo * n + hi, return_inverse=True)
    slot = inverse * 2 + side
    if np.bincount(slot, minlength=2 * len(keys)).max(initial=0) > 1:
        raise ValueError("two triangles on the same side of an edge: overlapping or clockwise")
    cells = np.full(2 * len(keys), -1, dtype=np.int64)
    cells[slot] = owner
    edges = np.column_stack([keys // n, keys % n]) if n else np.empty((0, 2), np.int64)
    return CellEdges(edges=edges.astype(np.int64), cells=cells.reshape(-1, 2))


def power_centres(
    points: FloatArray, triangles: IntArray, radii: FloatArray | None = None
) -> FloatArray:
    """Power centres (N_t, 2) of ``triangles``: equal power |x − x_i|² − a_i² to
    their three grains; circumcentres when ``radii`` is None. Unit of ``points``."""
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    x0 = p[t[:, 0]]
    u, v = p[t[:, 1]] - x0, p[t[:, 2]] - x0
    w = np.zeros(len(p)) if radii is None else np.asarray(radii, dtype=np.float64) ** 2
    # Relative to the first corner, for precision: u·c = β1, v·c = β2.
    b1 = 0.5 * ((u**2).sum(axis=1) - w[t[:, 1]] + w[t[:, 0]])
    b2 = 0.5 * ((v**2).sum(axis=1) - w[t[:, 2]] + w[t[:, 0]])
    det = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    cx = (b1 * v[:, 1] - b2 * u[:, 1]) / det
    cy = (u[:, 0] * b2 - v[:, 0] * b1) / det
    return x0 + np.column_stack([cx, cy])


def boundary_slivers(
    points: FloatArray,
    triangles: IntArray,
    max_angle_deg: float = 150.0,
    radii: FloatArray | None = None,
) -> BoolArray:
    """Mask (Nt,) of hull triangles to drop: peeled until no boundary triangle is a sliver.

    Why: the triangulation fills the convex hull of the centres, so grains lying
    along a box wall are joined by flat triangles that are no pore of the pack —
    their area is tiny (or, with a row offset along the wall, a half cell), and
    their pore volume T·A − Σ wedges is meaningless or negative.  A triangle with
    an edge on the current boundary is such a sliver if an interior angle exceeds
    ``max_angle_deg`` or its power centre (circumcentre without ``radii``) lies
    beyond that boundary edge — then its dual Voronoi/power vertex is outside the
    pack and the cell is open to the wall.  All such triangles are dropped at
    once, the boundary moves in, and the test repeats until none qualifies, so
    the result does not depend on the triangles' order.
    """
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    ce = cell_edges(t)
    angle = _max_angle(p, t)
    centre = power_centres(p, t, radii)
    # Per edge, the triangle on the left (col 0) sees the edge as lo → hi.
    xi, xj = p[ce.edges[:, 0]], p[ce.edges[:, 1]]
    e = xj - xi
    # A right angle opposite the edge puts the centre on it, which is not beyond it.
    tol = 1e-9 * (e**2).sum(axis=1)
    outside = np.zeros(ce.cells.shape, dtype=bool)
    for col, sign in ((0, 1.0), (1, -1.0)):
        own = ce.cells[:, col]
        ok = own >= 0
        r = centre[own[ok]] - xi[ok]
        cross = e[ok, 0] * r[:, 1] - e[ok, 1] * r[:, 0]
        outside[ok, col] = sign * cross < -tol[ok]
    sliver = angle > np.deg2rad(max_angle_deg)
    drop = np.zeros(len(t), dtype=bool)
    while True:
        alive = np.where(ce.cells >= 0, ~drop[ce.cells], False)
        boundary = alive & ~alive[:, ::-1]  # the other side is gone or never was
        hit = boundary & (outside | sliver[ce.cells])
        new = np.unique(ce.cells[hit])
        if new.size == 0:
            return drop
        drop[new] = True


def _lower_hull(xy: FloatArray, w: FloatArray) -> IntArray:
    """Lower-hull triangles of (x, y, |x|² − w), ties kept as vertices.

    A grain Qhull leaves off a lower facet as coplanar is pushed below it by
    ``_TIE_PUSH`` and the hull rebuilt (at most ``_MAX_TIE_ROUNDS`` times; one is
    enough in every case met); a grain still tied after that stays hidden.
    """
    z = (xy**2).sum(axis=1) - w
    for _ in range(_MAX_TIE_ROUNDS + 1):
        # A point above the middle of the box makes the lifted set 3-D even when
        # all grains are co-power (e.g. on one circle), as Qhull's Qz does for
        # Delaunay; every facet through it faces up and is no cell.
        top = np.array([[0.0, 0.0, z.max() + np.ptp(z) + 1.0]])
        hull = ConvexHull(np.vstack([np.column_stack([xy, z]), top]), qhull_options="Qc")
        lower = hull.equations[:, 2] < -_LOWER_NZ
        tri = np.asarray(hull.simplices[lower], dtype=np.int64)
        used = np.zeros(len(xy) + 1, dtype=bool)
        used[tri.ravel()] = True
        cop = np.asarray(hull.coplanar, dtype=np.int64).reshape(-1, 3)
        tied = cop[(cop[:, 0] < len(xy)) & lower[cop[:, 1]], 0]
        tied = tied[~used[tied]]
        if tied.size == 0:
            return tri
        z = z.copy()
        z[tied] -= _TIE_PUSH
    return tri


def _canonical(xy: FloatArray, tri: IntArray) -> IntArray:
    """Counter-clockwise, degenerate ones dropped, each from its least index, sorted."""
    d1, d2 = xy[tri[:, 1]] - xy[tri[:, 0]], xy[tri[:, 2]] - xy[tri[:, 0]]
    area2 = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    keep = np.abs(area2) > 2.0 * _MIN_AREA
    tri, flip = tri[keep], area2[keep] < 0
    tri[flip] = tri[flip][:, [0, 2, 1]]
    roll = np.argmin(tri, axis=1)
    tri = np.take_along_axis(tri, (roll[:, None] + np.arange(3)) % 3, axis=1)
    return tri[np.lexsort(tri.T[::-1])]


def _max_angle(p: FloatArray, t: IntArray) -> FloatArray:
    """Largest interior angle of each triangle, rad."""
    best = np.zeros(len(t))
    for k in range(3):
        a, b, c = p[t[:, k]], p[t[:, (k + 1) % 3]], p[t[:, (k + 2) % 3]]
        u, v = b - a, c - a
        ang = np.arctan2(np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]), (u * v).sum(axis=1))
        best = np.maximum(best, ang)
    return best


def _as_points(points: FloatArray) -> FloatArray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must be (N, 2), got {p.shape}")
    if len(p) < 3:
        raise ValueError(f"a triangulation needs at least 3 grains, got {len(p)}")
    if not np.isfinite(p).all():
        raise ValueError("points must be finite")
    order = np.lexsort(p.T[::-1])
    same = (p[order[1:]] == p[order[:-1]]).all(axis=1)
    if same.any():
        k = int(np.argmax(same))
        i, j = sorted((int(order[k]), int(order[k + 1])))
        raise ValueError(f"grains {i} and {j} have the same centre {p[i].tolist()}")
    return p


def _as_radii(radii: FloatArray, n: int) -> FloatArray:
    a = np.asarray(radii, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"radii must be ({n},), got {a.shape}")
    if not (np.isfinite(a).all() and (a > 0).all()):
        raise ValueError("radii must be finite and positive")
    return a
