"""The coupling loop stops the mechanics at the first solve past the model's validity.

A grain that left its lattice neighbours no longer flanks the throats the flow
reads radii off, and the linear spring chains would carry it on without bound
(S8 on spring at n = 50: 149 mm, 74 grain diameters, before this stop; with
moving pore volumes the collapsed cells then broke the pressure factorization).
From that solve on the grains stay put and the flow runs alone to breakthrough.
"""

from __future__ import annotations

import numpy as np
import pytest

import hmpnm
from hmpnm.case import paper


def _after(hist, event):
    return hist[hist["event"] > event]


@pytest.mark.slow
def test_s8_with_moving_volumes_reaches_breakthrough_with_the_grains_held_after_event_1():
    r = hmpnm.run(paper("S8"), backend="spring", pore_volumes="moving")
    s = r.summary
    assert s["breakthrough"] and s["pore_volumes"] == "moving"
    assert s["valid"] is False
    # The very first solve moves a grain 11.5 diameters and 0.28 of the domain.
    assert s["mechanics_stopped_at_event"] == 1
    assert "grain diameters" in s["mechanics_stopped_reason"]
    assert "of the domain" in s["mechanics_stopped_reason"]
    later = _after(r.history, 1)
    assert len(later) and not later["coupled"].any()
    assert set(later["max_displacement_m"]) == {s["max_displacement_m"]}


@pytest.mark.slow
def test_the_mechanics_stops_at_the_first_coupled_event_past_one_grain_diameter_once_open():
    """S16, n = 50, spring: the stop event is the first coupled event whose largest
    displacement so far exceeds one grain diameter (2 mm) with a contact open so
    far, read off the history rows, not off the loop's own bookkeeping."""
    r = hmpnm.run(paper("S16"), backend="spring")
    s = r.summary
    d = 2.0 * r.case.grains.radius_m
    coupled = r.history[r.history["coupled"]]
    u = np.maximum.accumulate(coupled["max_displacement_m"].to_numpy())
    opened = np.maximum.accumulate(coupled["open_contacts"].to_numpy()) > 0
    past = np.flatnonzero(opened & (u > d))
    assert past.size, "S16 at n = 50 is expected to leave validity on spring"
    first = int(coupled["event"].iloc[past[0]])
    assert s["mechanics_stopped_at_event"] == first
    assert "grain diameters" in s["mechanics_stopped_reason"]
    assert 1 < first < s["events"]
    assert not _after(r.history, first)["coupled"].any()
    u_final = np.hypot(*r.fields["grain_displacement_m"].T).max()
    assert u_final == pytest.approx(s["max_displacement_m"], rel=1e-12)


class _Walker:
    """A stub mechanics backend: each solve moves one free grain 0.5 mm further in x
    and reports the pack fractured, so the one-diameter limit (2 mm for a = 1 mm) is
    first exceeded at the 5th solve (2.5 mm; the 4th is 2.0 mm, not beyond it)."""

    name = "walker-test"
    deformable = True

    def __init__(self):
        self.solves = 0

    def build(self, spec):
        self.spec = spec
        self.x = spec.positions.copy()
        self.grain = int(np.flatnonzero(~spec.fixed[:, 0])[0])

    def apply_forces(self, forces):
        pass

    def solve(self):
        from hmpnm.backends.base import SolveInfo

        self.solves += 1
        self.x[self.grain, 0] += 0.5e-3
        return SolveInfo(
            converged=True, iterations=1, residual=0.0, open_contacts=1, fractured=True
        )

    def positions(self):
        return self.x.copy()


def _couple_walker(stop, rebuild=None, backend=None):
    from hmpnm.backends.base import pack_spec
    from hmpnm.coupling import CouplingPolicy, couple
    from hmpnm.jobs.run import make_engine
    from hmpnm.network import from_case

    case = paper("S17").replace(**{"network.n": 8})
    assert case.grains.radius_m == 1e-3
    net = from_case(case)
    be = backend or _Walker()
    policy = CouplingPolicy(every=3, refine=False, stop_outside_validity=stop)
    out = couple(
        net, make_engine(case, net), be, pack_spec(net, case), policy=policy, max_events=10**6,
        rebuild=rebuild,
    )  # fmt: skip
    return out, be


def test_the_stop_comes_at_the_first_solve_past_one_diameter_and_no_solve_follows():
    from hmpnm.physics.validity import DEFAULT_LIMITS

    out, be = _couple_walker(DEFAULT_LIMITS)
    coupled = [r["event"] for r in out.history if r["coupled"]]
    assert coupled == [3, 6, 9, 12, 15] and be.solves == 5
    assert out.mechanics_stopped_at == 15
    assert "grain diameters" in out.mechanics_stopped_reason
    assert out.max_displacement == pytest.approx(2.5e-3, rel=1e-12)
    assert out.breakthrough


def test_without_the_stop_the_mechanics_is_solved_to_the_end():
    out, be = _couple_walker(None)
    coupled = [r["event"] for r in out.history if r["coupled"]]
    assert out.mechanics_stopped_at is None and be.solves == len(coupled) > 5
    assert out.max_displacement == pytest.approx(0.5e-3 * be.solves, rel=1e-12)


class _Stalled(_Walker):
    """A stub whose 2nd solve stalls the way S48's relaxation did at n = 50 (no
    equilibrium, grains barely moved, the tangent positive definite), reported as
    neither converged nor unstable."""

    name = "stalled-test"

    def solve(self):
        from hmpnm.backends.base import SolveInfo

        self.solves += 1
        bad = self.solves == 2
        detail = {"non_positive_pivots": 0, "limit_point": True, "relaxation_moved_radii": 1e-3}
        return SolveInfo(
            converged=not bad, iterations=1, residual=0.5 if bad else 0.0, open_contacts=0,
            fractured=False, unstable=False, details={"unstable": detail} if bad else {},
        )  # fmt: skip


def test_a_solve_neither_converged_nor_unstable_is_raised_not_a_verdict():
    """A solver limit is never a physical outcome: the coupling raises
    MechanicsDidNotConverge naming the event and the residual."""
    from hmpnm.backends.base import pack_spec
    from hmpnm.coupling import CouplingPolicy, couple
    from hmpnm.errors import MechanicsDidNotConverge
    from hmpnm.jobs.run import make_engine
    from hmpnm.network import from_case

    case = paper("S17").replace(**{"network.n": 8})
    net = from_case(case)
    at_6 = r"at event 6 did not converge \(residual 0.5\)"
    with pytest.raises(MechanicsDidNotConverge, match=at_6):
        couple(
            net, make_engine(case, net), _Stalled(), pack_spec(net, case),
            policy=CouplingPolicy(every=3, refine=False), max_events=10**6,
        )  # fmt: skip


class _Raises(_Walker):
    """A stub whose 2nd solve raises the backend's own MechanicsDidNotConverge."""

    name = "raises-test"

    def solve(self):
        from hmpnm.errors import MechanicsDidNotConverge

        if self.solves == 1:  # the 2nd solve
            raise MechanicsDidNotConverge("stub: it stalled", history=[(0, 1.0, 0.0)])
        return super().solve()


def test_a_backends_solver_failure_names_the_event_and_keeps_its_history():
    from hmpnm.backends.base import pack_spec
    from hmpnm.coupling import CouplingPolicy, couple
    from hmpnm.errors import MechanicsDidNotConverge
    from hmpnm.jobs.run import make_engine
    from hmpnm.network import from_case

    case = paper("S17").replace(**{"network.n": 8})
    net = from_case(case)
    with pytest.raises(MechanicsDidNotConverge, match=r"^at event 6: stub: it stalled$") as err:
        couple(
            net, make_engine(case, net), _Raises(), pack_spec(net, case),
            policy=CouplingPolicy(every=3, refine=False), max_events=10**6,
        )  # fmt: skip
    assert err.value.history == [(0, 1.0, 0.0)]


class _Flowed(_Walker):
    """A stub whose 2nd solve is `unstable` because its relaxation moved a grain 3
    radii without settling (grains moving without bound under a fixed load)."""

    name = "flowed-test"

    def solve(self):
        from hmpnm.backends.base import SolveInfo

        self.solves += 1
        bad = self.solves == 2
        detail = {
            "non_positive_pivots": 0, "limit_point": True, "relaxation_moved_radii": 3.0,
            "relaxation_outcome": "flowed",
        }  # fmt: skip
        return SolveInfo(
            converged=not bad, iterations=1, residual=0.0, open_contacts=0, fractured=False,
            unstable=bad, details={"unstable": detail} if bad else {},
        )  # fmt: skip


def test_a_relaxation_that_flowed_is_named_lost_stability():
    from hmpnm.backends.base import pack_spec
    from hmpnm.coupling import CouplingPolicy, couple
    from hmpnm.jobs.run import make_engine
    from hmpnm.network import from_case

    case = paper("S17").replace(**{"network.n": 8})
    net = from_case(case)
    out = couple(
        net, make_engine(case, net), _Flowed(), pack_spec(net, case),
        policy=CouplingPolicy(every=3, refine=False), max_events=10**6,
    )  # fmt: skip
    assert out.mechanics_stopped_at == 6
    assert out.mechanics_stopped_reason == "the pack lost stability"


def test_with_the_network_following_no_grain_travel_stops_the_mechanics():
    """With a rebuild policy (the network follows the grains) the default limits lose
    their grain-travel ones: the walker's grain goes 0.5 mm a solve through its
    lattice neighbours' squares, the network is rebuilt, and the mechanics is solved
    at every coupled event to breakthrough (max |u| = 0.5 mm × solves, to 1e-12)."""
    from hmpnm.coupling import RebuildPolicy
    from hmpnm.physics.validity import DEFAULT_LIMITS

    out, be = _couple_walker(DEFAULT_LIMITS, RebuildPolicy(disorder=0.3, seed=0))
    coupled = [r["event"] for r in out.history if r["coupled"]]
    assert out.mechanics_stopped_at is None and be.solves == len(coupled) > 5
    assert out.max_displacement == pytest.approx(0.5e-3 * be.solves, rel=1e-12)
    assert out.max_displacement > 2 * 2e-3 and len(out.rebuilds) >= 1 and out.breakthrough


class _Overlapping(_Walker):
    """The walker, reporting a contact overlap of 0.6 radii from its 3rd solve on."""

    def solve(self):
        info = super().solve()
        info.details["max_overlap_m"] = 0.6e-3 if self.solves >= 3 else 1e-5
        return info


def test_with_the_network_following_an_overlap_past_hertz_still_stops_it():
    """Rebuilding keeps the limits the model needs: an overlap of 0.6 radii (Hertz's
    range: 0.5) stops the mechanics at the 3rd solve (event 9), as without rebuild."""
    from hmpnm.coupling import RebuildPolicy
    from hmpnm.physics.validity import DEFAULT_LIMITS

    out, be = _couple_walker(DEFAULT_LIMITS, RebuildPolicy(disorder=0.3, seed=0), _Overlapping())
    assert out.mechanics_stopped_at == 9 and be.solves == 3
    assert "Hertz" in out.mechanics_stopped_reason
    assert "grain diameters" not in out.mechanics_stopped_reason


class _SpringWalker(_Walker):
    """The walker as a backend whose contacts do not follow the grains (as spring)."""

    follows_grains = False


def test_on_a_backend_that_does_not_follow_the_travel_limit_stays_with_rebuild():
    """With a rebuild policy on a backend whose chains are the initial lattice's
    (``follows_grains`` False, as "spring"), the one-diameter limit still stops the
    mechanics at the 5th solve (event 15), as without rebuild."""
    from hmpnm.coupling import RebuildPolicy
    from hmpnm.physics.validity import DEFAULT_LIMITS

    out, be = _couple_walker(DEFAULT_LIMITS, RebuildPolicy(disorder=0.3, seed=0), _SpringWalker())
    assert out.mechanics_stopped_at == 15 and be.solves == 5
    assert "grain diameters" in out.mechanics_stopped_reason
