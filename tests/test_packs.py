"""Packs and the networks derived from them (MODEL.md §12)."""

from __future__ import annotations

import numpy as np
import pytest

from hmpnm.network import lattice
from hmpnm.packs.geometry import cell_volumes, force_map, polygon_centroids
from hmpnm.packs.hexagonal import hexagonal_pack
from hmpnm.physics.forces import force_matrix, throat_radii
from hmpnm.testing.lattice import landed_lattice

ARRAYS = (
    "pore_coords throat_conns throat_radius throat_length throat_share pore_volume outlets "
    "particle_coords throat_particles throat_axis pore_particles particle_fixed pore_share"
).split()


@pytest.mark.parametrize(
    "kw",
    [
        dict(n=7, seed=3, spacing=1.923e-3),
        dict(n=9, domain="full", seed=1, spacing=1.9e-3),
        dict(n=4, disorder=0.0, throat_length="diameter"),
        dict(n=50, seed=0, spacing=2e-3 - 7.7e-5),
        # S36's spacing (σ'/E* = 0.5, d = 0.35 a): the outlets once took in side
        # cells near a corner, and S36's run changed (1616 events to 1356)
        dict(n=12, seed=0, spacing=3.49036375552686e-4),
        dict(n=13, domain="full", seed=2, spacing=3.49e-4),
    ],
)
def test_square_pack_network_equals_the_landed_lattice_bit_for_bit(kw):
    new, old = lattice(**kw), landed_lattice(**kw)
    for name in ARRAYS:
        a, b = getattr(new, name), getattr(old, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    for name in ("n", "domain", "grain_radius", "spacing", "inlet", "side"):
        assert getattr(new, name) == getattr(old, name), name


def test_general_force_map_is_the_lattice_corner_rule_bit_for_bit():
    net = lattice(12, seed=2, spacing=1.93e-3)
    old = force_matrix(net.pore_particles, net.grain_radius, net.n_particles)
    p = np.random.default_rng(0).uniform(-1e3, 5e3, net.n_pores)
    assert np.array_equal(net.force_map @ p, old @ p)
    assert net.force_map.nnz == old.nnz


def test_throat_separation_along_the_initial_pair_direction_is_the_axial_rule():
    net = lattice(10, seed=1, spacing=1.95e-3)
    rng = np.random.default_rng(4)
    x = net.particle_coords + rng.normal(0, 2e-5, net.particle_coords.shape)
    r_min = 5e-6
    # MODEL.md §5: a pair's axial separation (x for a pair along x, y along y).
    ia = 2 * net.throat_particles[:, 0] + net.throat_axis
    ib = 2 * net.throat_particles[:, 1] + net.throat_axis
    xf, x0f = x.ravel(), net.particle_coords.ravel()
    old = np.maximum(net.throat_radius + 0.5 * ((xf[ib] - xf[ia]) - (x0f[ib] - x0f[ia])), r_min)
    new = throat_radii(
        x, net.particle_coords, net.throat_particles, net.throat_direction, net.throat_radius,
        r_min,
    )  # fmt: skip
    assert np.array_equal(new, old)


def test_lattice_closed_forms_are_the_general_rules_to_1e_12():
    """The square lattice's pore centres and unstrained pore volume (8 − 4π/3)a³ are
    the general cell rules evaluated on the lattice (centroids; at spacing 2a)."""
    a = 1e-3
    net = lattice(7, grain_radius=a, spacing=2 * a, domain="full")
    c = polygon_centroids(net.particle_coords, net.cells)
    np.testing.assert_allclose(c, net.pore_coords, rtol=1e-12, atol=1e-15)
    v = cell_volumes(net.particle_coords, net.particle_radius, net.cells, 2 * a)
    np.testing.assert_allclose(v, net.pore_volume, rtol=1e-12)


def test_uniform_pressure_leaves_interior_grains_unloaded_on_a_hexagonal_pack():
    pack, cells = hexagonal_pack(9, 9, 1e-3, 1.95e-3, "quarter")
    m = force_map(pack.positions, pack.radii, cells, pack.thickness_m)
    f = (m @ np.full(cells.n_pores, 1e3)).reshape(2, -1).T
    interior = pack.walls == 0
    assert np.abs(f[interior]).max() < 1e-12 * 1e3 * pack.thickness_m * 1e-3
    assert np.abs(f[~interior]).max() > 1e-4


def _random_net(pack_seed: int, n: int = 12, **changes):
    from hmpnm.case import paper
    from hmpnm.network import from_case

    case = paper("S17").replace(
        **{"network.pack": "random", "network.n": n, "network.pack_seed": pack_seed, **changes}
    )
    return from_case(case)


def test_random_pack_network_is_deterministic_per_seed_and_seeds_differ():
    a, b, c = _random_net(4), _random_net(4), _random_net(5)
    for name in ("particle_coords", "throat_conns", "throat_radius", "pore_volume", "outlets"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.n_particles == c.n_particles == 13**2
    assert not np.array_equal(a.particle_coords, c.particle_coords)


def test_random_pack_network_has_its_outlets_on_the_outlet_walls_and_inlet_at_the_corner():
    from hmpnm.packs.pack import BOTTOM, LEFT

    net = _random_net(1)
    pack, cells = net.pack, net.cells
    x1, y1 = pack.box[2], pack.box[3]
    # every outlet pore has an edge of two grains on the left or the bottom wall
    g, gn = cells.grains, cells.grains[cells.next_corner]
    for wall in (LEFT, BOTTOM):
        on = ((pack.walls[g] & wall) != 0) & ((pack.walls[gn] & wall) != 0)
        assert set(cells.corner_pore[on]) <= set(np.flatnonzero(net.outlets))
    assert net.outlets.sum() > 0 and not net.outlets[net.inlet]
    d = np.hypot(net.pore_coords[:, 0] - x1, net.pore_coords[:, 1] - y1)
    assert net.inlet == int(np.argmin(d))
    # supports: grains on the left or bottom wall held, the rest free or rolling
    held = net.particle_fixed
    on_lb = (pack.walls & (LEFT | BOTTOM)) != 0
    assert held[on_lb].all() and not held[pack.walls == 0].any()
    assert np.all(net.pore_volume > 0)
    assert pack.info["coordination"] > 3.5 and 0.8 < pack.info["packing_fraction"] < 1.0


@pytest.mark.parametrize("pack_seed", [0, 1, 2])
def test_every_boundary_pore_along_an_outlet_wall_is_an_outlet(pack_seed):
    """A boundary cell edge (one pore only) whose two grains stand within a grain
    diameter of the left or bottom wall (centre to wall) makes its pore an outlet:
    no stretch of an outlet wall is sealed off (the peeled slivers set some grains
    back from the wall)."""
    net = _random_net(pack_seed)
    pack, cells = net.pack, net.cells
    x = pack.positions
    d = 2.0 * pack.radii.max()
    edges = {}
    for k in range(cells.n_pores):
        ring = cells.grains[cells.indptr[k] : cells.indptr[k + 1]]
        for a, b in zip(ring, np.roll(ring, -1), strict=True):
            edges.setdefault((min(a, b), max(a, b)), []).append(k)
    for (a, b), pores in edges.items():
        if len(pores) != 1:
            continue
        by_left = x[a, 0] - pack.box[0] < d and x[b, 0] - pack.box[0] < d
        by_bottom = x[a, 1] - pack.box[1] < d and x[b, 1] - pack.box[1] < d
        if by_left or by_bottom:
            assert net.outlets[pores[0]], (a, b, pores)
