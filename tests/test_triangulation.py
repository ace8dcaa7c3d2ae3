"""The pores of a disk pack (MODEL.md §12): the Delaunay / regular triangulation of
the grain centres, its edges and its boundary slivers, checked against independent
geometry (and against CGAL where its bindings are installed)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from hmpnm.packs.triangulation import (
    boundary_slivers,
    cell_edges,
    power_centres,
    triangulate,
)


def random_grains(n: int, seed: int, spread: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """n centres uniform in a box of ~n grain areas (mm) and radii U[0.8, 1.2]·spread mm:
    spread > 1 makes grains overlap enough that some power cells are empty."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(n * np.pi)
    return rng.random((n, 2)) * side, rng.uniform(0.8, 1.2, n) * spread


def hexagonal(cols: int, rows: int, d: float = 2.0) -> np.ndarray:
    """A perfect hexagonal lattice of spacing d: rows of cols grains, odd rows offset d/2."""
    k = np.arange(cols * rows)
    r, c = k // cols, k % cols
    return np.column_stack([(c + 0.5 * (r % 2)) * d, r * d * np.sqrt(3) / 2])


def tri_set(t: np.ndarray) -> set[tuple[int, ...]]:
    return {tuple(r) for r in np.sort(t, axis=1).tolist()}


def signed_areas(p: np.ndarray, t: np.ndarray) -> np.ndarray:
    u, v = p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]
    return 0.5 * (u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_equal_radii_regular_triangulation_is_delaunay(seed):
    """Equal weights shift every lifted point by one constant: the same lower hull.
    Exact: the sets of triangles are equal."""
    p, _ = random_grains(300, seed)
    a = np.full(len(p), 1.1)
    reg = triangulate(p, a, weighted=True)
    dl = triangulate(p)
    assert reg.kind == "regular" and dl.kind == "delaunay"
    assert tri_set(reg.triangles) == tri_set(dl.triangles) == tri_set(Delaunay(p).simplices)
    assert not reg.hidden.any() and not dl.hidden.any()
    assert triangulate(p, a).kind == "delaunay"  # weighted=None: equal radii need no weights


@pytest.mark.parametrize("spread", [1.0, 2.0])
def test_regular_triangulation_has_empty_power_circles(spread):
    """No grain has a power distance to a triangle's power centre below the triangle's
    own; power centres solved here independently (3 × 3 system per triangle).
    Tolerance 1e-9 of the box width squared."""
    p, a = random_grains(200, seed=7, spread=spread)
    t = triangulate(p, a)
    assert t.kind == "regular"
    if spread > 1:
        assert t.hidden.any()  # the case that matters: grains left out
    tri = t.triangles
    # |x_i|² − a_i² = 2 c·x_i + (π − |c|²) for the triangle's three grains.
    m = np.concatenate([2 * p[tri], np.ones((*tri.shape, 1))], axis=2)
    rhs = (p[tri] ** 2).sum(axis=2) - a[tri] ** 2
    sol = np.linalg.solve(m, rhs[..., None])[..., 0]
    c = sol[:, :2]
    own = sol[:, 2] + (c**2).sum(axis=1)
    power = ((c[:, None, :] - p[None, :, :]) ** 2).sum(axis=2) - a[None, :] ** 2  # (Nt, N)
    tol = 1e-9 * np.ptp(p, axis=0).max() ** 2
    assert (power >= own[:, None] - tol).all()
    np.testing.assert_allclose(
        np.take_along_axis(power, tri, axis=1), own[:, None] * [1, 1, 1], atol=tol
    )
    np.testing.assert_allclose(power_centres(p, tri, a), c, atol=1e-9 * np.ptp(p))


def test_grain_inside_three_large_ones_is_hidden():
    """A small grain whose power circle the three around it cover has an empty cell."""
    p = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, np.sqrt(3)], [1.0, 0.6]])
    a = np.array([1.2, 1.2, 1.2, 0.1])
    t = triangulate(p, a)
    assert t.hidden.tolist() == [False, False, False, True]
    assert t.triangles.tolist() == [[0, 1, 2]]


def test_tied_grain_is_kept_as_vertex():
    """A grain exactly on a facet's power circle (a single-point power cell) is kept,
    as CGAL keeps it and as Delaunay keeps cocircular grains."""
    p = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [0.0, 0.0]])
    a = np.array([np.sqrt(1.25)] * 4 + [0.5])  # power of the centre: 1 − 1.25 = −0.25 = −0.5²
    t = triangulate(p, a)
    assert not t.hidden.any()
    assert len(t.triangles) == 4 and (t.triangles == 4).any(axis=1).all()


@pytest.mark.parametrize(
    "case", ["random delaunay", "random regular", "overlapping regular", "hexagonal", "circle"]
)
def test_triangles_are_ccw_and_tile_the_convex_hull(case):
    """Every signed area > 0; the areas add up to the hull's to 1e-12 relative
    (the hexagonal lattice has collinear grains along its hull, the circle is
    all cocircular)."""
    if case == "hexagonal":
        p, a = hexagonal(9, 7), None
    elif case == "circle":
        ang = 2 * np.pi * np.arange(24) / 24
        p, a = np.column_stack([np.cos(ang), np.sin(ang)]) * 5 + 100.0, None
    else:
        p, a = random_grains(250, seed=3, spread=2.0 if case.startswith("overlapping") else 1.0)
        if case == "random delaunay":
            a = None
    t = triangulate(p, a, weighted=a is not None or None)
    area = signed_areas(p, t.triangles)
    assert (area > 0).all()
    assert area.sum() == pytest.approx(ConvexHull(p).volume, rel=1e-12)


def test_hexagonal_lattice_gives_equilateral_triangles():
    """Interior: six equilateral triangles (sides d to 1e-12 relative) round every grain,
    two per grain; what is not equilateral is the 120° triangles of the zigzag sides,
    which boundary_slivers drops (their circumcentre lies beyond the hull edge)."""
    cols, rows, d = 10, 9, 2.0
    p = hexagonal(cols, rows, d)
    for t in (triangulate(p), triangulate(p, np.full(len(p), 0.9), weighted=True)):
        tri = t.triangles
        drop = boundary_slivers(p, tri)
        keep = tri[~drop]
        sides = np.linalg.norm(p[keep] - p[np.roll(keep, 1, axis=1)], axis=2)
        np.testing.assert_allclose(sides, d, rtol=1e-12)
        assert len(keep) == 2 * (cols - 1) * (rows - 1)
        # The dropped ones: two sides d, one √3·d (the 120° triangles).
        gone = np.sort(np.linalg.norm(p[tri[drop]] - p[np.roll(tri[drop], 1, axis=1)], axis=2))
        np.testing.assert_allclose(gone, [[d, d, np.sqrt(3) * d]] * len(gone), rtol=1e-12)
        # Between two even rows on the left, two odd rows on the right (rows odd).
        assert len(gone) == (rows + 1) // 2 - 1 + rows // 2 - 1
        dist = np.linalg.norm(p[:, None] - p[None, :], axis=2)
        inner = (np.abs(dist - d) < 1e-9 * d).sum(axis=1) == 6  # a full ring of neighbours
        assert inner.sum() == (cols - 2) * (rows - 2)
        assert (np.bincount(keep.ravel(), minlength=len(p))[inner] == 6).all()


def test_cell_edges_interior_by_two_hull_by_one_and_euler():
    """Interior edges have a triangle on each side, hull edges one; the left cell walks
    i → j counter-clockwise; 3·Nt = 2·interior + hull; V − E + F = 1; the hull edges
    are the convex hull's polygon. Exact counts."""
    p, a = random_grains(300, seed=11, spread=2.0)
    t = triangulate(p, a)
    ce = cell_edges(t.triangles)
    e, c = ce.edges, ce.cells
    assert (e[:, 0] < e[:, 1]).all()
    assert (np.lexsort(e.T[::-1]) == np.arange(len(e))).all()
    n_cells = (c >= 0).sum(axis=1)
    assert set(n_cells.tolist()) <= {1, 2}
    assert (ce.on_hull == (n_cells == 1)).all()
    assert 3 * len(t.triangles) == 2 * (~ce.on_hull).sum() + ce.on_hull.sum()
    vertices = (~t.hidden).sum()
    assert vertices - len(e) + len(t.triangles) == 1
    for col, (i, j) in ((0, (0, 1)), (1, (1, 0))):
        has = c[:, col] >= 0
        tri = t.triangles[c[has, col]]
        head_after_tail = (tri == e[has, i][:, None]) & (
            np.roll(tri, -1, axis=1) == e[has, j][:, None]
        )
        assert head_after_tail.any(axis=1).all()
    hull = ConvexHull(p)
    hull_edges = {tuple(sorted(s)) for s in hull.simplices.tolist()}
    assert {tuple(r) for r in e[ce.on_hull].tolist()} == hull_edges


def test_cell_edges_refuses_overlapping_triangles():
    with pytest.raises(ValueError, match="same side"):
        cell_edges(np.array([[0, 1, 2], [0, 1, 3]]))


def test_boundary_slivers_peel_to_a_fixed_point_independent_of_order():
    """Peeling again drops nothing; shuffling the triangles drops the same ones;
    only triangles on the peeled region's outer side go, never one whose three
    edges were all interior before the peel reached it."""
    p, a = random_grains(400, seed=5)
    t = triangulate(p, a)
    drop = boundary_slivers(p, t.triangles, radii=a)
    assert drop.any() and drop.mean() < 0.2
    assert not boundary_slivers(p, t.triangles[~drop], radii=a).any()
    perm = np.random.default_rng(0).permutation(len(t.triangles))
    again = boundary_slivers(p, t.triangles[perm], radii=a)
    assert tri_set(t.triangles[perm][again]) == tri_set(t.triangles[drop])
    # Kept triangles still form one valid triangulation with edges by one or two cells.
    ce = cell_edges(t.triangles[~drop])
    assert set((ce.cells >= 0).sum(axis=1).tolist()) <= {1, 2}


def test_boundary_slivers_drop_flat_hull_triangles():
    """A grain just inside a hull edge makes a triangle with an angle near 180°."""
    p = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0], [2.0, 0.05]])
    t = triangulate(p)
    assert len(t.triangles) == 4
    drop = boundary_slivers(p, t.triangles, max_angle_deg=150.0)
    assert tri_set(t.triangles[drop]) == {(0, 1, 4)}  # the rest are acute: kept


def test_same_input_same_arrays():
    """Qhull without joggle draws no random numbers: repeated calls give equal arrays."""
    p, a = random_grains(500, seed=2, spread=1.5)
    for radii in (None, a):
        one, two = triangulate(p, radii), triangulate(p.copy(), None if radii is None else a.copy())
        np.testing.assert_array_equal(one.triangles, two.triangles)
        np.testing.assert_array_equal(one.hidden, two.hidden)
        assert one.triangles.dtype == np.int64 and one.hidden.dtype == np.bool_
    np.testing.assert_array_equal(cell_edges(one.triangles).cells, cell_edges(two.triangles).cells)


def test_translation_and_scale_do_not_change_the_triangles():
    """The lifted hull is built on centred, unit-scaled coordinates: a pack in m
    far from the origin triangulates as the same pack in mm."""
    p, a = random_grains(300, seed=4, spread=1.5)
    mm = triangulate(p, a)
    m = triangulate(p * 1e-3 + 5.0, a * 1e-3)
    np.testing.assert_array_equal(mm.triangles, m.triangles)
    np.testing.assert_array_equal(mm.hidden, m.hidden)


@pytest.mark.parametrize(
    ("points", "radii", "match"),
    [
        ([[0, 0], [1, 0]], None, "at least 3"),
        ([[0, 0], [1, 0], [2, 0]], None, "collinear"),
        ([[0, 0], [1, 0], [0, 1], [1, 0]], None, "same centre"),
        ([[0, 0], [1, 0], [np.nan, 1]], None, "finite"),
        ([[0, 0], [1, 0], [0, 1]], [1.0, -1.0, 1.0], "positive"),
    ],
)
def test_bad_input_is_refused(points, radii, match):
    with pytest.raises(ValueError, match=match):
        triangulate(np.array(points, float), None if radii is None else np.array(radii))


def test_weighted_without_radii_is_refused():
    with pytest.raises(ValueError, match="radii"):
        triangulate(np.random.default_rng(0).random((5, 2)), weighted=True)


def test_regular_triangulation_matches_cgal():
    """The same triangles and hidden grains as CGAL's Regular_triangulation_2
    (weights a², exact predicates), as YADE's PFV builds it. Exact set equality."""
    pytest.importorskip("CGAL")
    from CGAL.CGAL_Kernel import Point_2, Weighted_point_2
    from CGAL.CGAL_Triangulation_2 import Regular_triangulation_2

    for spread in (1.0, 2.0, 3.0):
        p, a = random_grains(400, seed=9, spread=spread)
        rt = Regular_triangulation_2()
        rt.insert(
            [
                Weighted_point_2(Point_2(float(x), float(y)), float(r * r))
                for (x, y), r in zip(p, a, strict=True)
            ]
        )
        index = {(float(x), float(y)): i for i, (x, y) in enumerate(p)}

        def idx(v, index=index) -> int:
            w = v.point()
            return index[(w.x(), w.y())]

        theirs = {tuple(sorted(idx(f.vertex(k)) for k in range(3))) for f in rt.finite_faces()}
        hidden = {idx(v) for v in rt.hidden_vertices()} if rt.number_of_hidden_vertices() else set()
        t = triangulate(p, a)
        assert tri_set(t.triangles) == theirs
        assert set(np.flatnonzero(t.hidden).tolist()) == hidden
