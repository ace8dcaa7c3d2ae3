"""Where each method breaks, and that hmpnm says so (docs/stability.md).

Every test drives a method into a failure mode and asserts the failure is
detected and reported as intended — a flag, a named error, a refinement —
never a NaN, a hang or a silently wrong number.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import inlet_load, scene_of

import hmpnm
from hmpnm import flow, network
from hmpnm.backends import get
from hmpnm.case import paper
from hmpnm.errors import CaseError, MechanicsDidNotConverge

DEM = [
    pytest.param("yade", marks=pytest.mark.requires_yade),
    pytest.param("liggghts", marks=pytest.mark.requires_liggghts),
]


def _case(n=10, **changes):
    return paper("S17").replace(**{"network.n": n, **changes})


# -- fracture ------------------------------------------------------------------------
def test_fracture_past_pc_over_pfrac_1_spring_reports_it_with_finite_positions():
    """γ = 10 N/m on soft, barely confined grains: Pc/Pfrac ≈ 1.03."""
    from hmpnm.physics import dimensionless as dl

    case = _case(
        10,
        **{
            "fluids.interfacial_tension_N_per_m": 10.0,
            "grains.effective_modulus_Pa": 1.5e5,
            "grains.confining_stress_Pa": 1.0,
            "fluids.invading_viscosity_Pa_s": 1e-3,
            "injection.rate_m3_per_s": 1e-9,
        },
    )
    assert dl.numbers(case)["Pc_over_Pfrac"] > 1.0
    r = hmpnm.run(case, backend="spring")
    s = r.summary
    assert s["fractured"] is True
    assert np.all(np.isfinite(r.fields["grain_positions_m"]))
    assert math.isfinite(s["max_displacement_m"]) and s["deformed"]


@pytest.mark.parametrize("name", DEM)
def test_fracture_dem_backends_report_lost_contacts(name):
    case = _case(8)
    net, spec = scene_of(case)
    with get(name)() as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 3.0))
        info = be.solve()
    assert info.fractured and info.open_contacts > 0
    assert np.all(np.isfinite(be.positions()))


# -- buckling ------------------------------------------------------------------------
@pytest.mark.parametrize("name", DEM)
def test_buckling_frictionless_dem_lattice_rearranges_spring_carries_on(name):
    """Above n ≈ 10 a frictionless pre-compressed square lattice buckles with no load
    at all (MODEL.md §7); the spring model cannot, so it stays put — which is where
    its answer stops being trustworthy."""
    case = _case(
        12, **{"grains.friction_coefficient": 0.0, "dem.jitter": 1e-4, "dem.settle_steps": 30000}
    )
    net, spec = scene_of(case)
    zero = np.zeros((net.n_particles, 2))
    with get(name)() as be:
        be.build(spec)
        be.apply_forces(zero)
        info = be.solve()
    assert info.rearranged and info.details["contacts_gained"] > 0
    with get("spring")() as be:
        be.build(spec)
        be.apply_forces(zero)
        sinfo = be.solve()
        assert not sinfo.rearranged
        assert np.abs(be.positions() - spec.positions).max() <= 1e-15


# -- coarse coupling -----------------------------------------------------------------------
def test_coarse_coupling_is_detected_and_refined():
    """Every 100 events, S17's first mechanics solve moves throats by far more than
    the bound (5 % of a/2): reported, and the interval is halved as the run goes."""
    coarse = hmpnm.run(_case(20), coupling_every=100).summary
    assert coarse["coupling_too_coarse"] is True
    assert coarse["coupling_refinements"][0]["every"] == 100
    assert coarse["coupling_every_final"] < 100
    fine = hmpnm.run(_case(20), coupling_every=1).summary
    assert fine["coupling_too_coarse"] is False
    kept = hmpnm.run(_case(20), coupling_every=100, refine_coupling=False).summary
    assert kept["coupling_too_coarse"] is True and kept["coupling_every_final"] == 100


# -- DEM time step ----------------------------------------------------------------------
@pytest.mark.parametrize("name", DEM)
def test_dem_time_step_above_the_stable_limit_is_a_named_error(name):
    case = _case(6, **{"dem.timestep_safety": 3.0, "dem.max_steps": 20000})
    net, spec = scene_of(case)
    with get(name)() as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 0.1))
        with pytest.raises(MechanicsDidNotConverge, match="critical step"):
            be.solve()


# -- vanishing Q ------------------------------------------------------------------------
def test_vanishing_rate_reduces_to_invasion_percolation_without_tiny_steps():
    """Q = 1e-17 m³/s (Ca ~ 1e-15): one event per filled pore — IP's order and number
    of steps — with enormous but finite times, not a million tiny steps (the engine
    steps event by event, so its event count is its step count)."""
    net = network.lattice(16, seed=3)
    eng = flow.DynamicDrainage(
        net,
        interfacial_tension=0.045,
        invading_viscosity=1e-3,
        defending_viscosity=1e-3,
        rate=1e-17,
    )
    events = eng.run()
    ip = flow.invasion_percolation(net, 0.045)
    assert len(events) == ip.breakthrough_step
    assert [e.pore for e in events] == ip.pores_until_breakthrough()[1:].tolist()
    assert all(math.isfinite(e.time) and e.time > 0 for e in events)


def test_rate_below_resolution_says_to_use_invasion_percolation():
    net = network.lattice(8, seed=3)
    with pytest.raises(CaseError, match="quasi-static"):
        flow.DynamicDrainage(
            net,
            interfacial_tension=0.045,
            invading_viscosity=1e-3,
            defending_viscosity=1e-3,
            rate=1e-24,
        )


def test_fidelity_auto_takes_invasion_percolation_at_tiny_ca():
    s = hmpnm.run(_case(12, **{"injection.rate_m3_per_s": 1e-12}), fidelity="auto").summary
    assert s["fidelity"]["flow_mode"] == "quasi-static"
    assert "Ca" in s["fidelity"]["reason"]


# -- extreme moduli ---------------------------------------------------------------------
def test_enormous_modulus_is_the_rigid_limit_and_stays_finite():
    s = hmpnm.run(_case(10, **{"grains.effective_modulus_Pa": 1e13})).summary
    r = hmpnm.run(_case(10, **{"grains.effective_modulus_Pa": 1e13}), backend="rigid").summary
    assert math.isfinite(s["max_displacement_m"]) and s["max_displacement_m"] < 1e-8
    assert abs(s["saturation_at_breakthrough"] - r["saturation_at_breakthrough"]) < 1e-6


def test_tiny_modulus_stays_finite_and_flags_overlaps_beyond_the_radius():
    s = hmpnm.run(_case(10, **{"grains.effective_modulus_Pa": 5e3})).summary
    assert math.isfinite(s["max_displacement_m"])
    assert s["overlap_beyond_radius"] is True  # Hertz is out of its range: said so


def test_modulus_too_small_for_the_confinement_is_refused():
    with pytest.raises(CaseError, match="h0"):
        network.from_case(_case(6, **{"grains.effective_modulus_Pa": 1.0}))


@pytest.mark.requires_liggghts
def test_soft_particles_in_liggghts_build_and_relax():
    case = _case(6, **{"grains.effective_modulus_Pa": 5e4})
    net, spec = scene_of(case)
    with get("liggghts")() as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 0.1))
        info = be.solve()
    assert info.converged and np.all(np.isfinite(be.positions()))


# -- degenerate networks -------------------------------------------------------------------
def test_smallest_network_n2_runs_every_flow_mode():
    for mode in ("dynamic", "quasi-static"):
        s = hmpnm.run(_case(2, **{"run.flow_mode": mode})).summary
        assert s["breakthrough"] and s["events"] >= 1


def test_equal_radii_ties_are_broken_deterministically():
    """λ = 0: every entry pressure ties.  IP breaks ties by the lower throat index (the
    documented rule); the dynamic engine gives identical runs every time."""
    case = _case(10, **{"network.disorder": 0.0})
    a = [r["filled_pore"] for r in hmpnm.run(case).outcome.history]
    b = [r["filled_pore"] for r in hmpnm.run(case).outcome.history]
    assert a == b
    net = network.from_case(case)
    ip = flow.invasion_percolation(net, 0.045)
    # lowest throat index first among the inlet's equal throats
    first = min(t for t in range(net.n_throats) if net.inlet in net.throat_conns[t])
    assert ip.order[1] in net.throat_conns[first]


def test_outside_validity_line_names_how_the_pack_lost_stability():
    """The unstable line says what was shown: a tangent that is not positive
    definite, or a relaxation that flowed (a grain moved its 3 radii without settling;
    S8 on contact).  A relaxation that did neither is raised, never a line here."""
    from hmpnm.physics.validity import validity_reasons

    def line(detail):
        reasons = validity_reasons(
            radius=1e-3, domain_size=0.1, max_overlap=1e-6, max_displacement=1e-6,
            fractured=False, inlet_pressure=[1.0, 2.0], arrays={}, unstable_at_event=225,
            unstable_detail=detail,
        )  # fmt: skip
        assert len(reasons) == 1
        return reasons[0]

    assert "lost stability at event 225 (tangent stiffness not positive definite)" in line(
        {"non_positive_pivots": 10, "relaxation_moved_radii": 0.0}
    )
    assert "moved a grain 3.01 radii without settling" in line(
        {
            "non_positive_pivots": 0,
            "relaxation_moved_radii": 3.007,
            "relaxation_outcome": "flowed",
        }
    )
    assert "tangent stiffness not positive definite" in line(None)  # no account given


def test_following_limits_keep_all_but_the_grain_travel_limits():
    """A run whose network follows the grains ([run] rebuild) on a backend whose contacts
    follow them (not spring) is judged without the two
    grain-travel limits: a fractured pack that moved a grain 5 diameters and 0.4 of the
    domain is inside validity (outside with the defaults, for both reasons); an
    overlap of 0.6 radii and a see-saw inlet pressure are outside either way."""
    from hmpnm.physics.validity import (
        DEFAULT_LIMITS,
        following_limits,
        limits_for,
        validity_reasons,
    )

    def reasons(limits, **kw):
        args = dict(
            radius=1e-3, domain_size=0.025, max_overlap=1e-5, max_displacement=1e-2,
            fractured=True, inlet_pressure=[1.0, 2.0], arrays={},
        )  # fmt: skip
        args.update(kw)
        return validity_reasons(limits=limits, **args)

    follow = following_limits()
    assert limits_for("off") is DEFAULT_LIMITS and limits_for("triangulation") == follow
    assert limits_for("triangulation", follows_grains=False) is DEFAULT_LIMITS  # spring
    assert reasons(follow) == []
    default = reasons(DEFAULT_LIMITS)
    assert len(default) == 2 and "grain diameters" in default[1] and "domain" in default[0]
    assert len(reasons(follow, max_overlap=0.6e-3)) == 1
    assert "oscillates" in reasons(follow, inlet_pressure=[1.0, 10.0] * 8)[0]
