"""A pack that keeps moving within an event (issue 22): with a network that follows
the grains, a mechanics solve whose relaxation has carried a grain its travel mark
without settling returns the grains as they stand; the loop asks the flow for the
pressures on the moved grains (no pore filled) and solves again from there, until
an equilibrium or a bound that says the pack keeps flowing."""

from __future__ import annotations

from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from hmpnm import flow
from hmpnm.backends.base import SolveInfo, pack_spec
from hmpnm.case import paper
from hmpnm.coupling import CouplingPolicy, RebuildPolicy, couple
from hmpnm.coupling.loop import FLOWING_RESOLVES
from hmpnm.errors import FlowDidNotConverge
from hmpnm.jobs.run import drainage_inputs, make_engine
from hmpnm.network import from_case
from hmpnm.physics.validity import _unstable_reason


@cache
def _case(n: int = 12):
    return paper("S17").replace(**{"network.pack": "random", "network.n": n, "network.seed": 3})


def _engine(n: int = 12) -> flow.DynamicDrainage:
    case = _case(n)
    return flow.DynamicDrainage(from_case(case), **drainage_inputs(case))


def test_refreshed_pressure_is_the_field_the_next_event_solves_and_fills_nothing():
    """After new radii, refresh_pressure gives the field the next step's interval
    solves (to 1e-12 of the largest pressure) and leaves the invaded volumes, the
    time and the event count as they were."""
    eng = _engine()
    for _ in range(15):
        eng.step()
    rng = np.random.default_rng(2)
    eng.update_radii(eng.radius * (1.0 + 0.05 * rng.standard_normal(eng.radius.size)))
    vol, t, k = eng.invader_volume.copy(), eng.time, eng.events
    eng.refresh_pressure()
    refreshed = eng.pressure.copy()
    assert np.array_equal(eng.invader_volume, vol) and eng.time == t and eng.events == k
    eng.step(want_pressure=True)
    scale = float(np.abs(eng.pressure).max())
    assert np.abs(refreshed - eng.pressure).max() <= 1e-12 * scale


def test_refresh_retries_once_on_a_fresh_base_where_the_active_set_cycles(monkeypatch):
    """An active-set solve that does not converge on the kept base (Woodbury terms of
    throats opened many times wider) is solved once more after a refactorization —
    the field is then the one a fresh engine gives; a second failure raises
    FlowDidNotConverge, never a stale field."""
    eng = _engine()
    for _ in range(15):
        eng.step()
    eng.refresh_pressure()
    expected = eng.pressure.copy()
    core, real = eng._c, eng._c.pressure_now
    calls: list[int] = []

    def cycling_once(dvec, pressure):
        calls.append(eng.factorizations)
        return eng._core.NOT_CONVERGED if len(calls) == 1 else real(dvec, pressure)

    monkeypatch.setattr(core, "pressure_now", cycling_once)
    eng.refresh_pressure()
    assert len(calls) == 2 and calls[1] == calls[0] + 1  # refactorized in between
    assert np.abs(eng.pressure - expected).max() <= 1e-12 * np.abs(expected).max()
    monkeypatch.setattr(core, "pressure_now", lambda d, p: eng._core.NOT_CONVERGED)
    with pytest.raises(FlowDidNotConverge, match="did not converge"):
        eng.refresh_pressure()


class _Flowing:
    """A stub backend: at each coupled event its first ``moving`` solves return the
    grains as they stand (provisional, where allowed), each moving the free grains by
    a seeded random field of ``step`` radii; the next solve converges.  It records the
    forces it was given."""

    name = "flowing-test"
    deformable = True
    follows_grains = True

    def __init__(self, moving: int, step: float = 0.02, translate: bool = False):
        self.moving, self.step, self.rng = moving, step, np.random.default_rng(5)
        self.translate = translate  # move every grain by ``step`` radii in x instead
        self.left, self.forces, self.provisional_ok = moving, [], False

    def build(self, spec):
        self.x, self.free = spec.positions.copy(), ~spec.fixed.any(axis=1)
        self.a = float(np.mean(spec.grain_radii))

    def apply_forces(self, forces):
        self.forces.append(np.array(forces, dtype=float))

    def solve(self):
        k = int(self.free.sum())
        if self.translate:  # (no throat changes: the pack moves as one body)
            self.x[:, 0] += self.step * self.a
        else:
            self.x[self.free] += self.step * self.a * self.rng.standard_normal((k, 2))
        if self.provisional_ok and self.left > 0:
            self.left -= 1
            return SolveInfo(
                converged=False, iterations=1, residual=1.0, open_contacts=0, fractured=False,
                details={"provisional": {"moved_radii": self.step}},
            )  # fmt: skip
        self.left = self.moving
        return SolveInfo(
            converged=True, iterations=1, residual=0.0, open_contacts=0, fractured=False
        )

    def positions(self):
        return self.x.copy()


def _couple(backend, rebuild: RebuildPolicy | None, refine: bool = False, events: int = 10**6):
    case = _case()
    net = from_case(case)
    policy = CouplingPolicy(every=25, refine=refine, stop_outside_validity=None)
    engine = make_engine(case, net)
    out = couple(
        net, engine, backend, pack_spec(net, case), policy=policy, max_events=events,
        rebuild=rebuild,
    )  # fmt: skip
    return out, engine, net


def test_provisional_solves_see_the_pressures_on_the_moved_grains_and_conserve_volume_1e9():
    """Two provisional solves per coupled event: each is followed by a solve under
    forces the flow recomputed on the moved grains (they differ from the event's
    first; at breakthrough they stay), the count is kept, and Σ invading − initial
    inlet volume is Q·t within 1e-9 at breakthrough."""
    backend = _Flowing(moving=2)
    out, engine, net = _couple(backend, RebuildPolicy(disorder=0.3, seed=3))
    assert backend.provisional_ok and out.breakthrough and not out.unstable
    assert out.flowing_solves == 2 * out.coupling_steps
    assert len(backend.forces) == 3 * out.coupling_steps
    # (at breakthrough the flow is over: the last event's re-solves keep its forces)
    firsts, seconds = backend.forces[0:-3:3], backend.forces[1:-3:3]
    assert firsts and all(not np.array_equal(a, b) for a, b in zip(firsts, seconds, strict=True))
    assert np.array_equal(backend.forces[-3], backend.forces[-2])
    q, v0 = engine.rate, net.pore_volume[net.inlet]
    inj = q * out.final.time
    assert abs((out.final.saturation * out.pore_volume).sum() - v0 - inj) <= 1e-9 * inj


def test_without_a_following_network_no_solve_is_provisional():
    """Without a rebuild policy the backend is not told it may stop moving grains as
    they stand: every solve is an equilibrium, none is re-solved."""
    backend = _Flowing(moving=2)
    out, _, _ = _couple(backend, None)
    assert not backend.provisional_ok and out.flowing_solves == 0
    assert len(backend.forces) == out.coupling_steps


def test_a_pack_that_keeps_moving_is_reported_unstable_with_its_event():
    """A backend whose grains never settle: after FLOWING_RESOLVES re-solves in one
    event the pack keeps flowing — unstable at that event, the mechanics stopped
    there, and the validity line says so."""
    backend = _Flowing(moving=10**9, step=1e-4)
    out, _, _ = _couple(backend, RebuildPolicy(disorder=0.3, seed=3))
    assert out.unstable and out.breakthrough
    first = out.unstable_at[0]
    assert first["flow_resolves"] == FLOWING_RESOLVES
    assert out.mechanics_stopped_at == first["event"] == 25
    assert len(backend.forces) == FLOWING_RESOLVES + 1
    assert "kept flowing at event 25" in _unstable_reason(25, first)


def test_a_chain_of_solves_is_judged_for_a_coarse_interval_once_per_event():
    """Grains that keep moving within an event are no coarse interval: with the
    interval's refinement on, a throat-radius change past the bound is reported at
    most once per coupled event (the event's first solve), never once per re-solve."""
    backend = _Flowing(moving=2, step=0.02)
    out, _, _ = _couple(backend, RebuildPolicy(disorder=0.3, seed=3), refine=True, events=60)
    events = [c["event"] for c in out.coarse_steps]
    assert events and len(events) == len(set(events))
    assert out.flowing_solves == 2 * out.coupling_steps


def test_a_grain_carried_across_the_pack_ends_the_chain_at_once():
    """A solve chain whose grains have gone farther than the pack's side since the
    event began keeps flowing, without waiting for FLOWING_RESOLVES re-solves."""
    backend = _Flowing(moving=10**9, step=10.0, translate=True)
    out, _, net = _couple(backend, RebuildPolicy(disorder=0.3, seed=3))
    first = out.unstable_at[0]
    side = net.side / float(np.min(net.particle_radius))  # radii
    assert out.unstable and first["flow_resolves"] < FLOWING_RESOLVES
    assert (
        side
        < first["relaxation_moved_radii"]
        <= side + 10.0 * net.grain_radius / float(np.min(net.particle_radius))
    )
    assert "kept flowing at event 25" in _unstable_reason(25, first)


def test_contact_follows_S8_past_its_first_flow_to_hertz_range():
    """S8 at n = 20 on contact, coupled every 25 events, the network rebuilt: the
    relaxation of event 25 carries grains its 3-radii mark without settling (with the
    network held it is reported there: "the pack lost stability at event 25"); with
    the flow re-solved on the moved grains the chain ends in an equilibrium whose
    largest overlap is past Hertz's range (0.5 radii), and that is what the run says.
    The invaded volume stays Q·t within 1e-9."""
    import hmpnm

    case = paper("S8").replace(**{"network.n": 20, "run.rebuild": "triangulation"})
    r = hmpnm.run(case, backend="contact", coupling_every=25)
    s = r.summary
    assert s["rebuild"]["flowing_solves"] >= 1 and s["rebuild"]["count"] >= 1
    assert not s["unstable"] and s["mechanics_stopped_at_event"] == 25
    (why,) = s["validity_reasons"]
    assert "exceeds Hertz's range (≤ 0.5 radii)" in why
    out, first = r.outcome, from_case(case)
    inj = s["inputs"]["injection"]["rate_m3_per_s"] * s["time_s"]
    invaded = float((out.final.saturation * out.pore_volume).sum())
    assert abs(invaded - first.pore_volume[first.inlet] - inj) <= 1e-9 * inj


class _CountingFlowing(_Flowing):
    """_Flowing whose every solve reports one saddle left and one stall settled."""

    def solve(self):
        info = super().solve()
        return replace(info, details={**info.details, "saddles_left": 1, "stalls_settled": 1})


def test_a_chain_of_solves_counts_the_saddles_and_stalls_of_every_solve():
    """Two provisional solves per coupled event and the converged one: the run's
    saddles left and stalls settled count all three solves of each chain, not the
    last one only."""
    backend = _CountingFlowing(moving=2)
    out, _, _ = _couple(backend, RebuildPolicy(disorder=0.3, seed=3))
    assert out.flowing_solves == 2 * out.coupling_steps > 0
    assert out.saddles_left == 3 * out.coupling_steps
    assert out.stalls_settled == 3 * out.coupling_steps
