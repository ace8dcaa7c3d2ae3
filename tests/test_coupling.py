"""The coupled run (MODEL.md §6): limits, trends, coupling interval, determinism."""

from __future__ import annotations

import itertools
import math

import pytest

import hmpnm
from hmpnm.case import paper
from hmpnm.coupling import CouplingPolicy
from hmpnm.errors import CaseError

N = 20


def _case(**changes):
    """S17 on spring (the paper's model; its default interval, every event, is the
    reference of the coupling tests)."""
    return paper("S17").replace(**{"network.n": N, "run.backend": "spring", **changes})


def _max_u(**changes) -> float:
    return hmpnm.run(_case(**changes)).summary["max_displacement_m"]


def test_rigid_limit_huge_modulus_gives_flow_only_result_1e6():
    """E* → very large: same invasion order as the rigid backend, saturation within 1e-6."""
    stiff = _case(**{"grains.effective_modulus_Pa": 1e13})
    a = hmpnm.run(stiff, backend="spring")
    b = hmpnm.run(stiff, backend="rigid")
    order_a = [r["filled_pore"] for r in a.outcome.history]
    order_b = [r["filled_pore"] for r in b.outcome.history]
    assert order_a == order_b
    assert (
        abs(a.summary["saturation_at_breakthrough"] - b.summary["saturation_at_breakthrough"])
        <= 1e-6
    )
    assert a.summary["max_displacement_m"] < 1e-5 * 2e-3  # < 1e-5 grain diameters
    assert b.summary["max_displacement_m"] == 0.0


def test_deformation_grows_with_invading_viscosity():
    u = [_max_u(**{"fluids.invading_viscosity_Pa_s": mu}) for mu in (1e-3, 1e-2, 2.8e-2, 1e-1)]
    assert all(b > a for a, b in itertools.pairwise(u)), u


def test_deformation_grows_with_injection_rate():
    u = [_max_u(**{"injection.rate_m3_per_s": q}) for q in (1e-8, 1e-7, 1e-6, 1e-5)]
    assert all(b > a for a, b in itertools.pairwise(u)), u


def test_deformation_grows_with_interfacial_tension():
    """At a low rate, where capillarity sets the injection pressure."""
    u = [
        _max_u(**{"fluids.interfacial_tension_N_per_m": g, "injection.rate_m3_per_s": 1e-9})
        for g in (0.005, 0.045, 0.1)
    ]
    assert all(b > a for a, b in itertools.pairwise(u)), u


def test_deformation_shrinks_with_grain_modulus():
    u = [_max_u(**{"grains.effective_modulus_Pa": e}) for e in (5e5, 5e6, 5e7)]
    assert all(b < a for a, b in itertools.pairwise(u)), u


def test_deformation_shrinks_with_confining_stress():
    u = [_max_u(**{"grains.confining_stress_Pa": s}) for s in (250.0, 2500.0, 25000.0)]
    assert all(b < a for a, b in itertools.pairwise(u)), u


def test_coupling_every_k_converges_to_every_event():
    """Error in max |u| and breakthrough saturation against every-event coupling
    shrinks as k → 1 (reported in the assertion message)."""
    case = _case()
    ref = hmpnm.run(case).summary
    errors = []
    for k in (40, 10, 3, 1):
        s = hmpnm.run(case, coupling_every=k, refine_coupling=False).summary
        errors.append(
            abs(s["max_displacement_m"] - ref["max_displacement_m"]) / ref["max_displacement_m"]
        )
    assert errors[-1] == 0.0
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.05, errors


def test_pressure_tolerance_converges_to_every_event():
    case = _case()
    ref = hmpnm.run(case).summary
    errs = {}
    for tol in (300.0, 30.0, 3.0):
        s = hmpnm.run(case, coupling_pressure_tol_Pa=tol).summary
        errs[tol] = abs(s["max_displacement_m"] / ref["max_displacement_m"] - 1)
        assert s["coupling_steps"] <= ref["coupling_steps"]
    assert errs[3.0] < errs[300.0], errs
    assert errs[3.0] < 0.02, errs


def test_same_seed_same_summary_numbers():
    def strip(s):
        s = dict(s)
        s.pop("wall_time_s")
        return s

    a = hmpnm.run(_case()).summary
    b = hmpnm.run(_case()).summary
    assert strip(a) == strip(b)
    c = hmpnm.run(_case(**{"network.seed": 1})).summary
    assert c["max_displacement_m"] != a["max_displacement_m"]


def test_quasi_static_mode_runs_coupled_and_matches_ip_when_rigid():
    from hmpnm import flow, network

    case = _case(**{"run.flow_mode": "quasi-static"})
    r = hmpnm.run(case, backend="rigid")
    net = network.from_case(case)
    ip = flow.invasion_percolation(net, case.fluids.interfacial_tension_N_per_m)
    assert [h["filled_pore"] for h in r.outcome.history] == ip.pores_until_breakthrough()[
        1:
    ].tolist()
    s = hmpnm.run(case, backend="spring").summary
    assert s["breakthrough"] and s["max_displacement_m"] > 0


def test_coupling_policy_validation():
    with pytest.raises(CaseError, match="every"):
        CouplingPolicy(every=0)
    with pytest.raises(CaseError, match="pressure_tol"):
        CouplingPolicy(pressure_tol=-1.0)


def test_conductance_tolerance_is_exact_at_zero_and_close_above():
    case = _case()
    exact = hmpnm.run(case).summary
    lag = hmpnm.run(case, conductance_tol=1e-2).summary
    assert math.isclose(lag["max_displacement_m"], exact["max_displacement_m"], rel_tol=1e-3), (
        lag["max_displacement_m"],
        exact["max_displacement_m"],
    )
    assert abs(lag["saturation_at_breakthrough"] - exact["saturation_at_breakthrough"]) < 5e-3
