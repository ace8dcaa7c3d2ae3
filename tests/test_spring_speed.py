"""The coupling step's per-event maps, precomputed or compiled, against the plain
functions they replace (the oracles): equal bit for bit, on the lattice (quarter
and full domain, grains moved as far as the validity limits allow) and on directions
that are not axes; and a coupled S17 run that uses them equal to one on the oracles."""

from __future__ import annotations

import numpy as np
import pytest

import hmpnm
from hmpnm import network as nw
from hmpnm.case import paper
from hmpnm.coupling import loop as coupling
from hmpnm.physics.forces import throat_radii, throat_radius_rule
from hmpnm.physics.pore import moving_pore_volumes, moving_volume_rule

A = 1e-3  # grain radius, m
S = 2.0 * A - 0.077 * A  # a compressed lattice spacing 2a − h0, m


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float).view(np.int64)


def _moved(net, scale: float, seed: int) -> np.ndarray:
    """The network's grains each moved by a seeded normal displacement of ``scale`` a."""
    rng = np.random.default_rng(seed)
    return net.particle_coords + scale * A * rng.standard_normal(net.particle_coords.shape)


NETS = {
    "quarter": lambda: nw.lattice(12, spacing=S, grain_radius=A, disorder=0.3, seed=3),
    "full": lambda: nw.lattice(9, domain="full", spacing=S, grain_radius=A, seed=1),
}


@pytest.mark.parametrize("kind", NETS)
@pytest.mark.parametrize("scale", [0.0, 1e-6, 1e-3, 0.05, 0.4])
def test_throat_radius_rule_equals_throat_radii_bitwise(kind, scale):
    net = NETS[kind]()
    x0 = net.particle_coords
    r_min = 0.01 * 0.5 * A
    rule = throat_radius_rule(
        x0, net.throat_particles, net.throat_direction, net.throat_radius, r_min
    )
    for seed in range(3):
        x = _moved(net, scale, seed)
        want = throat_radii(
            x, x0, net.throat_particles, net.throat_direction, net.throat_radius, r_min
        )
        np.testing.assert_array_equal(_bits(rule(x)), _bits(want))
    if scale >= 0.4:  # the floor r_min was reached: the max() is exercised
        assert np.any(want == r_min)


def test_throat_radius_rule_on_directions_that_are_not_axes_bitwise():
    net = NETS["quarter"]()
    rng = np.random.default_rng(5)
    ang = rng.uniform(0.0, 2.0 * np.pi, net.n_throats)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    x0 = net.particle_coords
    rule = throat_radius_rule(x0, net.throat_particles, e, net.throat_radius, 1e-6)
    x = _moved(net, 0.05, 2)
    want = throat_radii(x, x0, net.throat_particles, e, net.throat_radius, 1e-6)
    np.testing.assert_array_equal(_bits(rule(x)), _bits(want))


@pytest.mark.parametrize("kind", NETS)
@pytest.mark.parametrize("scale", [0.0, 1e-6, 1e-3, 0.05, 0.3])
def test_moving_volume_rule_equals_moving_pore_volumes_bitwise(kind, scale):
    net = NETS[kind]()
    x0 = net.particle_coords
    mirrors = net.mirror_lines
    assert (kind == "quarter") == bool(mirrors)  # both corner maps are exercised
    rule = moving_volume_rule(x0, net.pore_particles, net.pore_volume, net.pore_share, A, mirrors)
    for seed in range(3):
        x = _moved(net, scale, seed)
        want = moving_pore_volumes(
            x, x0, net.pore_particles, net.pore_volume, net.pore_share, A, mirrors
        )
        np.testing.assert_array_equal(_bits(rule(x)), _bits(want))
    if scale == 0.0:
        np.testing.assert_array_equal(want, net.pore_volume)


def test_moving_volume_rule_keeps_the_floor_bitwise():
    """Cells that shrink by more than their (here small) initial volume V0 fall to
    the floor fraction of V0."""
    net = NETS["full"]()
    x0 = net.particle_coords
    x = x0.copy()
    x[:, 1] *= 0.9
    v0 = 0.05 * net.pore_volume
    rule = moving_volume_rule(x0, net.pore_particles, v0, net.pore_share, A)
    want = moving_pore_volumes(x, x0, net.pore_particles, v0, net.pore_share, A)
    np.testing.assert_array_equal(_bits(rule(x)), _bits(want))
    assert np.any(want == 0.01 * v0)


def test_coupled_run_on_the_rules_equals_the_run_on_the_oracles(monkeypatch):
    """S17 at n = 12, spring every event with moving pore volumes: every history row
    and the final fields equal bit for bit a run whose coupling step calls the plain
    functions (throat_radii, moving_pore_volumes)."""
    case = paper("S17").replace(**{"network.n": 12})
    fast = hmpnm.run(case, backend="spring")

    def slow_radius(net, x_ref, r0, r_min):
        tp, e = net.throat_particles, net.throat_direction
        return lambda x: throat_radii(x, x_ref, tp, e, r0, r_min)

    def slow_volume(net, x0):
        args = (net.pore_particles, net.pore_volume, net.pore_share, net.grain_radius)
        return lambda x: moving_pore_volumes(x, x0, *args, net.mirror_lines)

    monkeypatch.setattr(coupling, "radius_rule", slow_radius)
    monkeypatch.setattr(coupling, "volume_rule", slow_volume)
    slow = hmpnm.run(case, backend="spring")
    assert fast.summary["solver"]["mechanics_iterations"] > 0

    def rows(r):  # all but the wall time
        return [{k: v for k, v in h.items() if k != "mechanics_wall_s"} for h in r.outcome.history]

    assert rows(fast) == rows(slow)
    for name in ("pressure", "positions", "throat_radius", "saturation"):
        a, b = getattr(fast.outcome.final, name), getattr(slow.outcome.final, name)
        np.testing.assert_array_equal(_bits(a), _bits(b))
    np.testing.assert_array_equal(fast.outcome.pore_volume, slow.outcome.pore_volume)
