"""The error-controlled coupling interval (run.coupling_motion_tol): the contact
backend's motion prediction is the pack's linear response, and an interval set by
it follows the every-event run where a fixed interval does not."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pytest

import hmpnm
from hmpnm.backends import get
from hmpnm.backends.base import pack_spec
from hmpnm.case import paper
from hmpnm.coupling import CouplingPolicy
from hmpnm.errors import CaseError
from hmpnm.network import from_case


@contextmanager
def _loaded_contact_pack(**changes):
    """S17's pack on contact (n = 10 and ``changes``), in equilibrium under random
    forces of 10⁻³ F0: (backend, those forces N, the positions m, the rng, F0 N)."""
    case = paper("S17").replace(**{"network.n": 10, **changes})
    net = from_case(case)
    spec = pack_spec(net, case)
    rng = np.random.default_rng(0)
    with get("contact")() as be:
        be.build(spec)
        f = rng.normal(size=(net.n_particles, 2)) * 1e-3 * spec.confining_force
        be.apply_forces(f)
        assert be.solve().converged
        yield be, f, be.positions(), rng, spec.confining_force


@pytest.mark.parametrize("scale", [1e-2, 1e-3])
def test_predicted_motion_is_the_linear_response_within_1_percent(scale):
    """Superposition: from an equilibrium under forces F, the motion predicted for
    F + dF (one solve on the last tangent) is the solved motion within 1 % of its
    largest component, for |dF| ~ ``scale`` × the confining force."""
    with _loaded_contact_pack() as (be, f1, x1, rng, f0):
        df = rng.normal(size=f1.shape) * scale * f0
        predicted = be.predict_motion(df)
        be.apply_forces(f1 + df)
        assert be.solve().converged
        solved = be.positions() - x1
    assert np.abs(solved).max() > 0
    assert np.abs(predicted - solved).max() < 0.01 * np.abs(solved).max()


def test_predicted_motion_on_a_random_pack_is_the_linear_response_after_each_solve_1_percent():
    """Off the lattice (Newton by GMRES) the prediction is made on a factor of its own
    at the last solve's state: within 1 % of the solved motion after each of three
    solves, and Newton's kept factor is left as it was."""
    with _loaded_contact_pack(**{"network.pack": "random"}) as (be, f, x, rng, f0):
        for _ in range(3):
            df = rng.normal(size=f.shape) * 1e-3 * f0
            newton_factor = be._lu
            predicted = be.predict_motion(df)
            assert be._lu is newton_factor
            be.apply_forces(f + df)
            assert be.solve().converged
            solved = be.positions() - x
            assert np.abs(solved).max() > 0
            assert np.abs(predicted - solved).max() < 0.01 * np.abs(solved).max()
            f, x = f + df, be.positions()


def test_a_backend_that_cannot_predict_motion_says_none():
    case = paper("S17").replace(**{"network.n": 6})
    net = from_case(case)
    with get("spring")() as be:
        be.build(pack_spec(net, case))
        assert be.predict_motion(np.zeros((net.n_particles, 2))) is None


def _err(a: dict, b: dict) -> float:
    return abs(a["max_displacement_m"] / b["max_displacement_m"] - 1)


@pytest.mark.parametrize("cid", ["S5", "S17"])
def test_motion_tolerance_follows_every_event_coupling_where_a_fixed_interval_does_not(cid):
    """At n = 20, motion_tol 0.1 keeps max |u| within 0.5 % of contact coupled at every
    event with at most half its solves (S5, fast injection: every 25 events is 36 % low)."""
    case = paper(cid).replace(**{"network.n": 20})
    every = hmpnm.run(case, backend="contact", coupling_every=1).summary
    adaptive = hmpnm.run(case, backend="contact", coupling_motion_tol=0.1).summary
    assert _err(adaptive, every) < 0.005
    assert adaptive["coupling_steps"] <= every["coupling_steps"] // 2
    assert adaptive["coupling"]["motion_tol"] == 0.1
    assert adaptive["coupling"]["motion_checks"] > 0
    assert adaptive["deformed"] == every["deformed"] and adaptive["valid"] == every["valid"]
    if cid == "S5":
        fixed = hmpnm.run(case, backend="contact", coupling_every=25, refine_coupling=False)
        assert _err(fixed.summary, every) > 0.3


def test_motion_tolerance_on_a_backend_that_cannot_predict_is_its_fixed_interval():
    case = paper("S17").replace(**{"network.n": 10})
    fixed = hmpnm.run(case, backend="spring", coupling_every=5, refine_coupling=False)
    asked = hmpnm.run(
        case, backend="spring", coupling_every=5, coupling_motion_tol=0.1, refine_coupling=False
    )
    assert asked.summary["coupling"]["motion_checks"] == 0
    assert asked.summary["coupling_steps"] == fixed.summary["coupling_steps"]
    assert asked.summary["max_displacement_m"] == fixed.summary["max_displacement_m"]


def test_motion_tolerance_is_refused_outside_its_range_and_beside_a_pressure_tolerance():
    with pytest.raises(CaseError) as exc:
        CouplingPolicy(motion_tol=0.0)
    assert str(exc.value) == "coupling motion_tol = 0.0: allowed range is (0, 1]"
    with pytest.raises(CaseError) as exc:
        paper("S17").replace(**{"run.coupling_motion_tol": 2.0})
    assert "allowed range is (0, 1]" in str(exc.value)
    with pytest.raises(CaseError) as exc:
        CouplingPolicy(motion_tol=0.1, pressure_tol=10.0)
    assert str(exc.value) == "coupling: motion_tol and pressure_tol exclude each other: give one"
    with pytest.raises(CaseError) as exc:
        paper("S17").replace(
            **{"run.coupling_motion_tol": 0.1, "run.coupling_pressure_tol_Pa": 10.0}
        )
    assert str(exc.value) == (
        "RunSettings.coupling_motion_tol and RunSettings.coupling_pressure_tol_Pa "
        "exclude each other: give one"
    )
    with pytest.raises(CaseError) as exc:
        paper("S17").replace(**{"run.coupling_motion_tol": 0.1, "run.fidelity": "auto"})
    assert "not with fidelity = 'auto'" in str(exc.value)
