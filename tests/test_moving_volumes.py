"""Pore volumes that change between events (Stepper.update_pore_volumes): the
storage term keeps volume conserved, and the compiled engine, its oracle and the
quasi-static stepper apply the same rule (docs/pore_volumes.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hmpnm import flow, network
from hmpnm.case import paper
from hmpnm.jobs.run import run
from hmpnm.testing import ReferenceDrainage

GAMMA = 0.045


def _kw(mu_in: float, ca: float) -> dict:
    rate = ca * GAMMA / mu_in * math.pi * 1e-6
    return dict(
        interfacial_tension=GAMMA, invading_viscosity=mu_in, defending_viscosity=1e-3, rate=rate
    )


def _volumes(net, rng, spread: float):
    """Volumes scattered by ±spread around the initial ones."""
    return net.pore_volume * (1.0 + spread * (2.0 * rng.random(net.n_pores) - 1.0))


def _balance_error(eng, v_inlet0: float) -> float:
    """|Q·t + owed − (invaded − V_inlet(0))| relative to Q·t."""
    injected = eng.rate * eng.time
    return abs(injected + eng.storage_owed - (eng.invaded_volume - v_inlet0)) / injected


@pytest.mark.parametrize(
    ("mu_in", "ca", "spread"),
    [(0.028, 1e-2, 0.2), (1e-5, 1e-2, 0.2), (0.028, 1e-6, 0.2), (0.028, 1e-2, 0.6)],
    ids=["M28", "M001", "lowCa", "M28-wide"],
)
def test_volume_conserved_with_moving_pore_volumes_1e9(mu_in, ca, spread):
    """Volumes redrawn (±spread) before every event: Q·t equals the invaded volume
    less the inlet pore's initial volume (and less the surplus not yet placed) after
    every event, to 1e-9 relative."""
    net = network.lattice(20, seed=5)
    eng = flow.DynamicDrainage(net, **_kw(mu_in, ca))
    v_inlet0 = float(net.pore_volume[net.inlet])
    rng = np.random.default_rng(1)
    worst, settled_late = 0.0, 0
    while not eng.done:
        eng.update_pore_volumes(_volumes(net, rng, spread))
        eng.step(want_pressure=False)
        worst = max(worst, _balance_error(eng, v_inlet0))
        settled_late += eng.storage_owed != 0.0
    assert eng.breakthrough
    assert worst <= 1e-9
    assert eng.saturation.max() <= 1.0 + 1e-12
    if spread > 0.5:
        assert settled_late > 0  # a surplus larger than an event's filling was carried


def test_update_pore_volumes_keeps_invading_fluid_and_fills_invaded_pores():
    """Invaded pores follow their volume (full); a partly filled pore keeps its
    invading volume (the defending fluid is displaced) unless it shrinks below it."""
    net = network.lattice(12, seed=2)
    eng = flow.DynamicDrainage(net, **_kw(0.028, 1e-2))
    while not np.any((eng.invader_volume > 0) & ~eng.invaded):
        eng.step()
    part = np.flatnonzero((eng.invader_volume > 0) & ~eng.invaded)
    held = eng.invader_volume[part].copy()
    v = net.pore_volume * 1.3
    v[part[0]] = 0.5 * held[0]  # squeezed below its invading fluid
    owed0 = eng.storage_owed
    before = eng.invaded_volume
    eng.update_pore_volumes(v)
    np.testing.assert_array_equal(eng.invader_volume[eng.invaded], v[eng.invaded])
    assert eng.invader_volume[part[0]] == v[part[0]]
    np.testing.assert_array_equal(eng.invader_volume[part[1:]], held[1:])
    assert eng.storage_owed - owed0 == pytest.approx(eng.invaded_volume - before, rel=1e-12)
    assert eng.total_volume == pytest.approx(v.sum(), rel=1e-15)
    with pytest.raises(ValueError, match="pore volumes"):
        eng.update_pore_volumes(-v)


def test_compiled_engine_equals_reference_oracle_with_moving_volumes_1e10():
    """Both engines take the same volume updates: the same events, times and
    saturations (the rule lives in Stepper, the timing in each engine's step).
    Invaded pores shrink and grow (surpluses and debts); the others only grow, as a
    pore squeezed below its invading fluid is full and ties at dt = 0 with any other
    such pore, which the two engines may break differently."""
    net = network.lattice(14, seed=7)
    kw = _kw(0.028, 1e-2)
    fast = flow.DynamicDrainage(net, max_rank=12, **kw)
    slow = ReferenceDrainage(net, solver="direct", **kw)
    rng = np.random.default_rng(4)
    ev_f, ev_s = [], []
    v = net.pore_volume.copy()
    while not fast.done:
        v = np.where(fast.invaded, _volumes(net, rng, 0.3), np.maximum(v, _volumes(net, rng, 0.3)))
        fast.update_pore_volumes(v)
        slow.update_pore_volumes(v)
        ev_f.append(fast.step())
        ev_s.append(slow.step())
    assert slow.done
    assert [e.pore for e in ev_f] == [e.pore for e in ev_s]
    t_f, t_s = np.array([e.time for e in ev_f]), np.array([e.time for e in ev_s])
    assert np.abs(t_f - t_s).max() <= 1e-10 * t_s.max()
    s_f, s_s = np.array([e.saturation for e in ev_f]), np.array([e.saturation for e in ev_s])
    assert np.abs(s_f - s_s).max() <= 1e-10


def test_quasi_static_stepper_conserves_volume_with_moving_volumes_1e12():
    net = network.lattice(16, seed=3)
    eng = flow.QuasiStaticDrainage(net, interfacial_tension=GAMMA, rate=1e-9)
    v_inlet0 = float(net.pore_volume[net.inlet])
    rng = np.random.default_rng(0)
    worst = 0.0
    while not eng.done:
        eng.update_pore_volumes(_volumes(net, rng, 0.4))
        eng.step()
        worst = max(worst, _balance_error(eng, v_inlet0))
    assert worst <= 1e-12


def test_coupled_run_with_moving_volumes_conserves_volume_1e9():
    """S17 at n = 12 on spring, every event, pore volumes from the grains: the
    history's Q·t against the final invaded volume, and the volumes did move."""
    case = paper("S17").replace(**{"network.n": 12})
    res = run(case, backend="spring", coupling_every=1, pore_volumes="moving")
    net = res.network
    f = res.fields
    invaded = float(np.sum(f["pore_saturation"] * f["pore_volume_m3"]))
    injected = res.summary["injected_volume_m3"]
    assert abs(injected - (invaded - net.pore_volume[net.inlet])) <= 1e-9 * injected
    assert res.summary["pore_volumes"] == "moving"
    assert res.summary["max_pore_volume_change"] > 1e-3
    assert not np.array_equal(f["pore_volume_m3"], f["pore_volume_initial_m3"])
