"""Pore volumes that follow the grains (MODEL.md §1): the cell formula against an
independent grid integration, and its lattice-level properties."""

from __future__ import annotations

import numpy as np
import pytest

from hmpnm import network as nw
from hmpnm.physics.pore import (
    cell_volume,
    lattice_cell_volume,
    mirrored_corners,
    moving_pore_volumes,
    pore_volume,
)

A = 1.0  # grain radius (the formula is scale-free; m)
H = 2.0 * A
S = 2.0 * A - 0.077 * A  # the compressed spacing 2a − h0 of S17 (h0 ≈ 0.077 a)

CELLS = {
    "square, touching grains": [[0, 0], [2, 0], [0, 2], [2, 2]],
    "square, overlapping grains": [[0, 0], [S, 0], [0, S], [S, S]],
    "sheared by 0.3 a": [[0, 0], [S, 0], [0.3, S], [S + 0.3, S]],
    "general quadrilateral": [[0, 0], [S, 0.1], [-0.1, S - 0.05], [S + 0.08, S + 0.05]],
}


def grid_volume(corners, a: float, h: float, solid: str, n: int) -> float:
    """Volume of the pore space of a cell by scanlines, independent of the
    wedge/lens decomposition: n rows (midpoint rule in y); each row cut exactly to
    the quadrilateral; along it, discs are removed exactly (the union of their
    chords) and spheres by the midpoint rule on n points (a point holds h less the
    longest vertical chord of a sphere, centred in the slab, through it)."""
    c = np.asarray(corners, float)[[0, 1, 3, 2]]  # counter-clockwise
    p, q = c, np.roll(c, -1, axis=0)
    y_lo, y_hi = c[:, 1].min(), c[:, 1].max()
    dy = (y_hi - y_lo) / n
    y = y_lo + (np.arange(n) + 0.5) * dy
    # x where each edge crosses each row (NaN where it does not)
    t = (y[:, None] - p[:, 1]) / (q[:, 1] - p[:, 1] + 1e-300)
    xc = np.where((t >= 0) & (t <= 1), p[:, 0] + t * (q[:, 0] - p[:, 0]), np.nan)
    xl, xr = np.nanmin(xc, axis=1), np.nanmax(xc, axis=1)
    half = np.sqrt(np.maximum(a * a - (y[:, None] - c[:, 1]) ** 2, 0.0))  # (n, 4)
    if solid == "sphere":
        s = (np.arange(n) + 0.5) / n
        x = xl[:, None] + (xr - xl)[:, None] * s  # (n rows, n points)
        r2 = np.min((x[:, :, None] - c[:, 0]) ** 2 + (y[:, None, None] - c[:, 1]) ** 2, axis=2)
        chord = 2.0 * np.sqrt(np.maximum(a * a - r2, 0.0))
        return float(np.sum(np.mean(h - chord, axis=1) * (xr - xl)) * dy)
    lo = np.clip(c[:, 0] - half, xl[:, None], xr[:, None])
    hi = np.clip(c[:, 0] + half, xl[:, None], xr[:, None])
    order = np.argsort(lo, axis=1)
    lo, hi = np.take_along_axis(lo, order, 1), np.take_along_axis(hi, order, 1)
    covered = np.zeros(n)
    reach = np.full(n, -np.inf)
    for k in range(4):  # sweep the sorted intervals: the union's length
        start = np.maximum(lo[:, k], reach)
        covered += np.maximum(hi[:, k] - start, 0.0)
        reach = np.maximum(reach, hi[:, k])
    return float(np.sum(h * (xr - xl - covered)) * dy)


def test_cell_volume_at_spacing_2a_is_the_papers_pore_volume_1e15():
    cube = np.array(CELLS["square, touching grains"], float) * 1e-3
    assert cell_volume(cube, 1e-3, 2e-3) == pytest.approx(pore_volume(1e-3), rel=1e-15)
    assert cell_volume(cube, 1e-3, 2e-3, "disc") == pytest.approx((8 - 2 * np.pi) * 1e-9, rel=1e-15)


@pytest.mark.parametrize("name", list(CELLS))
def test_cell_volume_of_spheres_equals_scanline_integration_1e5(name):
    """1000 rows × 1000 points: the integration's own error on these cells is
    ≤ 2.5e-6 (measured against 4000 × 4000), so 1e-5 relative."""
    exact = float(cell_volume(CELLS[name], A, H, "sphere"))
    assert abs(grid_volume(CELLS[name], A, H, "sphere", 1000) / exact - 1) <= 1e-5


@pytest.mark.parametrize("name", list(CELLS))
def test_cell_volume_of_discs_equals_scanline_integration_3e6(name):
    """20 000 rows, exact along each: the error falls as rows^-1.5 from ≤ 1.3e-5 at
    2000 rows (on these and on moved lattice cells), so ≤ 5e-7 here; 3e-6 relative."""
    exact = float(cell_volume(CELLS[name], A, H, "disc"))
    assert abs(grid_volume(CELLS[name], A, H, "disc", 20000) / exact - 1) <= 3e-6


def test_cell_volume_is_vectorized_over_cells():
    cells = np.array(list(CELLS.values()), float)
    one_by_one = [float(cell_volume(c, A, H)) for c in cells]
    np.testing.assert_allclose(cell_volume(cells, A, H), one_by_one, rtol=1e-15)


def _moved(net, seed: int = 0, scale: float = 0.05):
    """Grain positions after a smooth random motion that respects the supports."""
    rng = np.random.default_rng(seed)
    x0 = net.particle_coords
    u = scale * net.grain_radius * rng.standard_normal(x0.shape)
    u[net.particle_fixed] = 0.0
    return x0, x0 + u


def test_moving_pore_volumes_equal_the_initial_ones_at_zero_displacement_exactly():
    case_net = nw.lattice(8, spacing=S * 1e-3, grain_radius=1e-3)
    x0 = case_net.particle_coords
    v = moving_pore_volumes(
        x0, x0, case_net.pore_particles, case_net.pore_volume, case_net.pore_share, 1e-3
    )
    np.testing.assert_array_equal(v, case_net.pore_volume)


def test_cells_tile_the_quarter_domain_so_their_total_area_is_conserved_1e12():
    """With the supports of MODEL.md §4 (left and bottom held, top and right rollers)
    the cells' outer boundary cannot change its area: Σ ΔA = 0 for any motion.
    (Spacing 2a + margin, so that no lens term enters and V = 2a·A − const.)"""
    net = nw.lattice(10, grain_radius=1.0)
    x0, x = _moved(net)
    x0 = x0 * 1.2
    x = x * 1.2  # spacing 2.4 a: no grain overlap
    dv = moving_pore_volumes(x, x0, net.pore_particles, net.pore_volume, np.ones(100), 1.0)
    dv -= net.pore_volume
    assert abs(dv.sum()) <= 1e-12 * np.abs(dv).sum()
    assert np.abs(dv).max() > 1e-3  # the motion did change the cells


def test_moving_pore_volumes_change_by_share_times_the_cell_dilation():
    net = nw.lattice(4, spacing=S, grain_radius=A)
    x0, x = _moved(net, seed=3)
    v = moving_pore_volumes(
        x, x0, net.pore_particles, net.pore_volume, net.pore_share, A, net.mirror_lines
    )
    cx, c0 = (mirrored_corners(y, net.pore_particles, net.mirror_lines) for y in (x, x0))
    cells_x = np.array([grid_volume(c, A, H, "sphere", 1000) for c in cx])
    cells_0 = np.array([grid_volume(c, A, H, "sphere", 1000) for c in c0])
    expected = net.pore_volume + net.pore_share * (cells_x - cells_0)
    # scanline error at 1000² on moved cells: ≤ 1.5e-5 of a cell (measured against
    # 4000²) on each side, so 4e-5; the dilations are ~5 % of a cell
    np.testing.assert_allclose(v, expected, rtol=0, atol=4e-5 * pore_volume(A))
    assert np.abs(v - net.pore_volume).max() > 2e-2 * pore_volume(A)


def test_moving_pore_volumes_keep_a_floor():
    net = nw.lattice(3, grain_radius=A)
    x0 = net.particle_coords
    x = x0.copy()
    x[4] = x0[0] + [0.01, 0.01]  # the centre grain collapses onto the lower-left one
    v = moving_pore_volumes(
        x, x0, net.pore_particles, net.pore_volume, net.pore_share, A, net.mirror_lines
    )
    assert np.all(v >= 0.01 * net.pore_volume)


def test_lattice_cell_volume_equals_cell_volume_on_a_moved_lattice_1e14():
    """The lattice's fast path (wedges = one sphere, as the angles of a simple
    quadrilateral sum to 2π) against the general formula, on compressed moved cells."""
    net = nw.lattice(12, spacing=S, grain_radius=A)
    _, x = _moved(net, seed=5, scale=0.1)
    fast = lattice_cell_volume(x[net.pore_particles], A)
    np.testing.assert_allclose(fast, cell_volume(x[net.pore_particles], A, H), rtol=1e-14)


def test_quarter_mirror_cells_equal_the_full_domains_under_symmetric_motion_1e13():
    """A motion of the full domain symmetric about both centre lines: the quarter
    domain's pore volumes (its mirror cells built from its in-domain grains) equal
    the full domain's in the same quadrant, whatever the quarter's own grains on the
    far side of the mirror lines do (here: held, as the rollers hold them)."""
    n = 6
    full = nw.lattice(2 * n - 1, domain="full", spacing=S, grain_radius=A)
    quarter = nw.lattice(n, spacing=S, grain_radius=A)
    m = 2 * n  # full grains per side
    rng = np.random.default_rng(7)
    u = 0.05 * A * rng.standard_normal((m, m, 2))  # [J, I, (x, y)]
    u = (u + u[:, ::-1] * [-1, 1] + u[::-1, :] * [1, -1] + u[::-1, ::-1] * [-1, -1]) / 4
    x_full = full.particle_coords + u.reshape(-1, 2)
    vf = moving_pore_volumes(
        x_full,
        full.particle_coords,
        full.pore_particles,
        np.ones(full.n_pores),
        np.ones(full.n_pores),
        A,
    )
    x_q = quarter.particle_coords.copy().reshape(n + 1, n + 1, 2)
    x_q[:n, :n] += u[:n, :n]  # the quarter's in-domain grains; row and column n held
    vq = moving_pore_volumes(
        x_q.reshape(-1, 2), quarter.particle_coords, quarter.pore_particles,
        np.ones(quarter.n_pores), np.ones(quarter.n_pores), A, quarter.mirror_lines,
    )  # fmt: skip
    same = vf.reshape(2 * n - 1, 2 * n - 1)[:n, :n].ravel()
    np.testing.assert_allclose(vq, same, rtol=1e-13)
    assert np.abs(vq - 1).max() > 1e-2 * pore_volume(A)  # the volumes did change
