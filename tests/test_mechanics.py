"""Hertzian block-spring mechanics (MODEL.md §5): the laws, the solver, its failures."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from conftest import scene

from hmpnm import network, physics
from hmpnm.backends import get, names
from hmpnm.backends.spring import SpringBackend
from hmpnm.errors import BackendError, MechanicsDidNotConverge
from hmpnm.testing import solve_chains_reference

A, ESTAR, SIGMA = 1e-3, 5e5, 2.5e3


def _overlaps(spec, x):
    """Overlap of every lattice contact from positions (axial kinematics)."""
    a, b = spec.contacts[:, 0], spec.contacts[:, 1]
    ax = spec.contact_axis
    sep = x[b, ax] - x[a, ax]
    return 2 * spec.radius - sep


def test_hertz_uniform_confinement_gives_h0_on_every_contact_1e10():
    net, spec = scene(12)
    h0 = (3 * 4 * A * A * SIGMA / (4 * ESTAR * math.sqrt(A / 2))) ** (2 / 3)
    assert spec.initial_overlap == pytest.approx(h0, rel=1e-12)
    with SpringBackend() as be:
        be.build(spec)
        be.apply_forces(np.zeros((net.n_particles, 2)))
        info = be.solve()
        h = _overlaps(spec, be.positions())
    assert info.converged
    assert np.abs(h / h0 - 1).max() <= 1e-10
    f = physics.hertz_force(h, ESTAR, A)
    assert np.abs(f / (4 * A * A * SIGMA) - 1).max() <= 1e-10


def test_uniform_pore_pressure_moves_no_grain_1e15():
    net, spec = scene(12)
    forces = physics.pore_forces(np.full(net.n_pores, 5e3), net.pore_particles, A, net.n_particles)
    with SpringBackend() as be:
        be.build(spec)
        be.apply_forces(forces)
        be.solve()
        assert np.abs(be.positions() - spec.positions).max() <= 1e-15


def test_linear_pressure_field_gives_darcy_force_per_grain_1e12():
    """p = G·x on a lattice of spacing 2a: every interior grain feels −G (2a)³ along x."""
    net = network.lattice(8, grain_radius=A)
    grad = 1e5  # Pa/m
    p = grad * net.pore_coords[:, 0]
    f = physics.pore_forces(p, net.pore_particles, A, net.n_particles)
    m = net.n + 1
    grid = np.arange(m * m).reshape(m, m)
    interior = grid[1:-1, 1:-1].ravel()
    assert np.allclose(f[interior, 0], -grad * (2 * A) ** 3, rtol=1e-12, atol=0)
    assert np.abs(f[interior, 1]).max() <= 1e-12 * grad * (2 * A) ** 3


def test_force_matrix_equals_pore_forces_1e15():
    net = network.lattice(9, seed=2)
    p = np.random.default_rng(0).random(net.n_pores) * 1e4
    m = physics.force_matrix(net.pore_particles, A, net.n_particles)
    direct = physics.pore_forces(p, net.pore_particles, A, net.n_particles)
    assert np.abs((m @ p).reshape(2, -1).T - direct).max() <= 1e-15 * np.abs(direct).max()


def test_tangent_stiffness_equals_eq1_1e6():
    """dF/dh of the Hertz force equals K = 2E*√(ah/2) (the paper's Eq. 1)."""
    for h in (1e-6, 7.7e-5, 2e-4):
        eps = h * 1e-6
        num = (physics.hertz_force(h + eps, ESTAR, A) - physics.hertz_force(h - eps, ESTAR, A)) / (
            2 * eps
        )
        assert float(num) == pytest.approx(2 * ESTAR * math.sqrt(A * h / 2), rel=1e-6)
        assert float(physics.hertz_stiffness(h, ESTAR, A)) == pytest.approx(
            2 * ESTAR * math.sqrt(A * h / 2), rel=1e-14
        )


def test_small_point_load_matches_series_springs_1e4():
    """A small force δf on grain k of a confined chain of n contacts moves it by
    δf / (K0 (1/k + 1/(n−k))), K0 the tangent stiffness at h0 (to 1e-4)."""
    net, spec = scene(10)
    k0 = float(physics.hertz_stiffness(spec.initial_overlap, ESTAR, A))
    m = net.n + 1
    row, k = 5, 3
    grain = row * m + k
    df = 1e-6 * spec.confining_force
    forces = np.zeros((net.n_particles, 2))
    forces[grain, 0] = df
    with SpringBackend() as be:
        be.build(spec)
        be.apply_forces(forces)
        be.solve()
        dx = be.positions()[grain, 0] - spec.positions[grain, 0]
    expect = df / (k0 * (1 / k + 1 / (net.n - k)))
    assert dx == pytest.approx(expect, rel=1e-4)


@pytest.mark.parametrize("scale", [0.1, 1.0, 5.0])
def test_compiled_chains_equal_reference_oracle_1e12(scale):
    """The compiled chain solve equals the obvious vectorized one, opening contacts too."""
    net, spec = scene(14)
    rng = np.random.default_rng(3)
    p = (
        scale
        * 1e4
        * rng.random(net.n_pores)
        * np.exp(-np.hypot(*(net.pore_coords - net.pore_coords[net.inlet]).T) / 0.01)
    )
    forces = physics.pore_forces(p, net.pore_particles, A, net.n_particles)
    with SpringBackend() as be:
        be.build(spec)
        be.apply_forces(forces)
        be.solve()
        x = be.positions()
        for g in be.groups:
            free = g.grains[:, 1:-1]
            h, _, _, _ = solve_chains_reference(
                forces[free, g.axis[:, None]], g.length, A, ESTAR, 1e-10 * spec.confining_force
            )
            start = spec.positions[g.grains[:, 0], g.axis]
            ref = start[:, None] + np.cumsum(2 * A - h, axis=1)[:, :-1]
            assert np.abs(x[free, g.axis[:, None]] - ref).max() <= 1e-12


def test_contact_opening_gives_finite_positions_and_fracture_flag():
    net, spec = scene(12)
    p = 2e5 * np.exp(-np.hypot(*(net.pore_coords - net.pore_coords[net.inlet]).T) / 0.005)
    forces = physics.pore_forces(p, net.pore_particles, A, net.n_particles)
    with SpringBackend() as be, warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning spam either
        be.build(spec)
        be.apply_forces(forces)
        info = be.solve()
        x = be.positions()
    assert info.fractured and info.open_contacts > 0
    assert np.all(np.isfinite(x))
    h = _overlaps(spec, x)
    assert np.any(h < 0)  # gaps opened
    # Force balance along every chain, tolerance 1e-8·F0: closed contacts carry their
    # Hertz force (from the returned positions), open ones none.
    with SpringBackend() as be:
        be.build(spec)
        groups = be.groups
    worst = 0.0
    for g in groups:
        xa = x[g.grains, g.axis[:, None]]  # (chains, m) positions along each chain
        f_contact = physics.hertz_force(2 * A - np.diff(xa, axis=1), ESTAR, A)
        f_ext = forces[g.grains[:, 1:-1], g.axis[:, None]]
        residual = f_contact[:, :-1] - f_contact[:, 1:] + f_ext
        worst = max(worst, float(np.abs(residual).max()))
    assert worst <= 1e-8 * spec.confining_force
    # Held grains never move.
    assert np.array_equal(x[spec.fixed], spec.positions[spec.fixed])


def test_impossible_tolerance_raises_mechanics_did_not_converge():
    net, spec = scene(8)
    p = 3e3 * np.exp(-np.hypot(*(net.pore_coords - net.pore_coords[net.inlet]).T) / 0.01)
    forces = physics.pore_forces(p, net.pore_particles, A, net.n_particles)
    with SpringBackend(tol=0.0, max_iter=20) as be:
        be.build(spec)
        be.apply_forces(forces)
        with pytest.raises(MechanicsDidNotConverge, match="tolerance"):
            be.solve()


def test_registry_unknown_name_lists_known_ones():
    with pytest.raises(BackendError) as info:
        get("abaqus")
    for name in ("rigid", "spring"):
        assert name in str(info.value)
    assert {"rigid", "spring"} <= set(names())


def test_bad_forces_are_refused():
    net, spec = scene(6)
    with SpringBackend() as be:
        be.build(spec)
        with pytest.raises(BackendError, match="shape"):
            be.apply_forces(np.zeros((3, 2)))
        bad = np.zeros((net.n_particles, 2))
        bad[5, 0] = np.nan
        with pytest.raises(BackendError, match="finite"):
            be.apply_forces(bad)
