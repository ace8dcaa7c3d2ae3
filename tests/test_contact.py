"""Backend "contact" (MODEL.md §11): the DEM engines' Hertz–Mindlin law with grain
rotation, solved to quasi-static equilibrium by Newton.  Tests named after the law
they check, each with its tolerance."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import inlet_load, relaxed, scene

import hmpnm
from hmpnm.backends import get
from hmpnm.backends.contact_dynamic import MARK_EVERY
from hmpnm.backends.contact_law import (
    OPEN,
    SLIDE,
    STICK,
    contact_state,
    generalized_forces,
)
from hmpnm.case import paper
from hmpnm.errors import BackendError, MechanicsDidNotConverge
from hmpnm.physics.contact import (
    coulomb_tangential,
    hertz_force,
    mindlin_shear_modulus,
    mindlin_stiffness,
)

A = 1e-3
E_STAR = 5e5
NU = 0.3
MU = 0.5


def _pair(delta, s_ref=0.0, *, angle=0.3, shift=0.0, mu=MU, turn=0.0):
    """One contact between grains 0 and 1 at overlap ``delta`` along ``angle``; grain
    1 moved by ``shift`` along the tangent and both turned by ``turn`` (φ = a·θ, m)
    since a reference state with history ``s_ref``."""
    n = np.array([np.cos(angle), np.sin(angle)])
    t = np.array([-n[1], n[0]])
    d = (2 * A - delta) * n
    x = np.array([[0.0, 0.0], d + shift * t])
    phi = np.array([turn, turn])
    st = contact_state(
        x, phi, np.array([0]), np.array([1]), d[None, :], np.zeros(1), np.array([s_ref]),
        radius=A, modulus=E_STAR, shear_modulus=mindlin_shear_modulus(E_STAR, NU),
        friction=mu, tangent=True,
    )  # fmt: skip
    return st, n, t, x, phi


def test_hertz_one_contact_normal_force_and_direction_within_1e_12():
    """Fn = (4/3) E* √(a/2) δ^{3/2} along n = (x_j − x_i)/|x_j − x_i|, equal and
    opposite on the two grains; no tension once open (δ ≤ 0)."""
    delta = 7e-5
    st, n, _, _, _ = _pair(delta)
    fn = 4.0 / 3.0 * E_STAR * np.sqrt(A / 2) * delta**1.5
    assert st["fn"][0] == pytest.approx(fn, rel=1e-12)
    assert st["status"][0] == STICK
    f = generalized_forces(st, np.array([0]), np.array([1]), 2)
    assert np.allclose(f[1, :2], fn * n, rtol=1e-12, atol=0)
    assert np.allclose(f[0, :2], -fn * n, rtol=1e-12, atol=0)
    st_open, *_ = _pair(-1e-6)
    assert st_open["fn"][0] == 0 and st_open["ft"][0] == 0 and st_open["status"][0] == OPEN


def test_mindlin_tangential_force_is_minus_kt_s_then_capped_at_mu_fn_within_1e_12():
    """Stick: Ft = −kt·s, kt = 8G*√(R*δ), G* = Y/(4(1+ν)(2−ν)), Y = 2(1−ν²)E*, with s
    the tangential displacement of the contact points (shift − a(θ_i + θ_j)); slide:
    |Ft| = μ Fn and the history rescaled to |s| = μ Fn / kt (LIGGGHTS)."""
    delta = 7e-5
    kt = 8 * (2 * (1 - NU**2) * E_STAR / (4 * (1 + NU) * (2 - NU))) * np.sqrt(A / 2 * delta)
    assert float(mindlin_stiffness(delta, E_STAR, NU, A)) == pytest.approx(kt, rel=1e-12)
    fn = float(hertz_force(delta, E_STAR, A))
    small = 0.1 * MU * fn / kt
    st, *_ = _pair(delta, shift=small)
    assert st["status"][0] == STICK
    kt_s = float(mindlin_stiffness(st["overlap"][0], E_STAR, NU, A))
    assert st["ft"][0] == pytest.approx(-kt_s * st["s"][0], rel=1e-12)
    assert st["s"][0] == pytest.approx(small, rel=1e-4)  # the shift, on the turned tangent
    assert kt_s == pytest.approx(kt, rel=1e-4)
    # rotation alone: contact points slip by −a(θ_i + θ_j) = −2φ
    st_r, *_ = _pair(delta, turn=0.25 * small)
    assert st_r["ft"][0] == pytest.approx(kt * 0.5 * small, rel=1e-9)
    # torque −a·Ft on both grains: the φ-residual is −Ft
    f = generalized_forces(st, np.array([0]), np.array([1]), 2)
    assert np.allclose(f[:, 2], -st["ft"][0], rtol=1e-12)
    big = 3.0 * MU * fn / kt
    st_b, *_ = _pair(delta, shift=big)
    # (the tangential shift lengthens the pair a little: Fn and kt at its overlap)
    fn_b = float(hertz_force(st_b["overlap"][0], E_STAR, A))
    kt_b = float(mindlin_stiffness(st_b["overlap"][0], E_STAR, NU, A))
    assert st_b["status"][0] == SLIDE
    assert st_b["ft"][0] == pytest.approx(-MU * fn_b, rel=1e-12)
    assert st_b["s"][0] == pytest.approx(MU * fn_b / kt_b, rel=1e-12)
    ft, s_kept, sliding = coulomb_tangential([big, -small], kt, fn, MU)
    assert sliding.tolist() == [True, False]
    assert ft == pytest.approx([-MU * fn, kt * small], rel=1e-12)
    assert s_kept == pytest.approx([MU * fn / kt, -small], rel=1e-12)


@pytest.mark.parametrize("shift", [0.05, 3.0], ids=["stick", "slide"])
def test_exact_tangent_including_geometric_term_matches_finite_differences_within_1e_6(shift):
    """The 6×6 tangent of a contact (Hertz, Fn/L·(I − nnᵀ), Mindlin, Coulomb) against
    central differences of its forces, relative to its largest entry."""
    delta = 7e-5
    kt = float(mindlin_stiffness(delta, E_STAR, NU, A))
    fn = float(hertz_force(delta, E_STAR, A))
    st, _, _, x, phi = _pair(delta, s_ref=0.3 * MU * fn / kt, shift=shift * MU * fn / kt)
    jac = st["J"][0]
    d_ref = (x[1] - x[0])[None, :] - 1e-7
    q0 = np.column_stack([x, phi]).ravel()

    def forces(q):
        q = q.reshape(2, 3)
        s = contact_state(
            q[:, :2].copy(), q[:, 2].copy(), np.array([0]), np.array([1]), d_ref,
            np.zeros(1), np.array([0.3 * MU * fn / kt]), radius=A, modulus=E_STAR,
            shear_modulus=mindlin_shear_modulus(E_STAR, NU), friction=MU, tangent=False,
        )  # fmt: skip
        return generalized_forces(s, np.array([0]), np.array([1]), 2).ravel()

    st2 = contact_state(
        x, phi, np.array([0]), np.array([1]), d_ref, np.zeros(1),
        np.array([0.3 * MU * fn / kt]), radius=A, modulus=E_STAR,
        shear_modulus=mindlin_shear_modulus(E_STAR, NU), friction=MU, tangent=True,
    )  # fmt: skip
    jac = st2["J"][0]
    h = 1e-11
    fd = np.column_stack([(forces(q0 + h * e) - forces(q0 - h * e)) / (2 * h) for e in np.eye(6)])
    assert np.abs(jac - fd).max() <= 1e-6 * np.abs(jac).max()
    assert np.abs(jac).max() > 0


def test_force_balance_at_equilibrium_on_free_dofs_below_1e_6_f0():
    """After a solve under an inlet load of 0.1·F0 every free DOF's unbalanced force
    (and torque / a), recomputed from the contact law, is below the solver's
    tolerance 1e-6·F0, while the load is 1e5 times that."""
    net, spec = scene(10)
    f = inlet_load(net, spec, 0.1)
    with get("contact")() as be:
        be.build(spec)
        be.apply_forces(f)
        info = be.solve()
        x, phi = be.positions(), be.rotations() * spec.radius
        ci, cj, s_hist = be._ci, be._cj, be._s
    assert info.converged and not info.unstable
    # the committed history is the reference: zero further slip at this state
    st = contact_state(
        x, phi, ci, cj, x[cj] - x[ci], phi[ci] + phi[cj], s_hist, radius=spec.radius,
        modulus=spec.effective_modulus,
        shear_modulus=mindlin_shear_modulus(spec.effective_modulus, spec.poisson_ratio),
        friction=spec.friction_coefficient, tangent=False,
    )  # fmt: skip
    r = generalized_forces(st, ci, cj, spec.n_particles)
    r[:, :2] += f
    held = spec.fixed[:, 0] & spec.fixed[:, 1]
    free = np.column_stack([~spec.fixed, ~held])
    assert np.abs(r[free]).max() <= 1e-6 * spec.confining_force
    assert np.abs(f).max() >= 0.05 * spec.confining_force
    assert np.abs(st["ft"]).max() > 0  # friction is carrying load


@pytest.mark.requires_liggghts
@pytest.mark.requires_yade
def test_agrees_with_liggghts_and_yade_n10_within_1pct_max_u_and_rmsd():
    """S17's pack at n = 10 under an inlet load of 0.1·F0 (μ = 0.5): max |u| and the
    displacement-field RMSD within 1 % of the DEM max |u| (measured: LIGGGHTS +0.23 %,
    0.21 %; YADE +0.50 %, 0.43 %) — tighter than the 3 % / 5 % of the issue."""
    net, spec = scene(10)
    r = relaxed(("contact", "liggghts", "yade"), spec, inlet_load(net, spec, 0.1))
    uc = r["contact"][0]
    for dem in ("liggghts", "yade"):
        ud = r[dem][0]
        m_d = np.hypot(*ud.T).max()
        assert abs(np.hypot(*uc.T).max() / m_d - 1) < 0.01, dem
        assert hmpnm.physics.displacement_rmsd(uc, ud) / m_d < 0.01, dem
        assert r[dem][1].fractured == r["contact"][1].fractured
        assert r[dem][1].rearranged == r["contact"][1].rearranged is False


def test_frictionless_n8_stiff_grains_stay_stable():
    """The frictionless lattice is stable at n = 8 (MODEL.md §7): no negative pivot."""
    net, spec = scene(8, **{"grains.friction_coefficient": 0.0, "dem.jitter": 1e-4})
    with get("contact")() as be:
        be.build(spec)
        be.apply_forces(np.zeros((net.n_particles, 2)))
        info = be.solve()
    assert info.converged and not info.unstable


@pytest.mark.parametrize(("friction", "expect"), [(0.0, True), (0.5, False)])
def test_jittered_frictionless_n12_is_a_saddle_it_leaves_frictional_is_not(friction, expect):
    """Where both DEM engines rearrange (frictionless, n = 12, jitter 1e-4·a) the
    unloaded lattice is a saddle: the tangent's symmetric part has non-positive
    pivots.  With ``leave_saddles`` off that is reported ``unstable``; by default the
    pack is kicked off it and relaxes to an equilibrium whose tangent is positive
    definite, a grain more than a radius away: rearranged, not unstable.  μ = 0.5
    holds the same pack (no saddle), and its run is solved to the end inside
    validity."""
    changes = {"grains.friction_coefficient": friction, "dem.jitter": 1e-4}
    net, spec = scene(12, **changes)
    with get("contact")(leave_saddles=False) as be:
        be.build(spec)
        be.apply_forces(np.zeros((net.n_particles, 2)))
        info = be.solve()
    assert info.unstable is expect
    assert (info.details["non_positive_pivots"] > 0) is expect
    with get("contact")() as be:
        be.build(spec)
        be.apply_forces(np.zeros((net.n_particles, 2)))
        info = be.solve()
        moved = float(np.hypot(*(be.positions() - spec.positions).T).max()) / spec.radius
        assert be._unstable_mode() is None
    assert info.converged and not info.unstable
    assert info.details["non_positive_pivots"] == 0
    assert (info.details["saddles_left"] > 0) is expect
    assert (moved > 1.0) is expect and info.rearranged is expect
    if not expect:
        s = _buckling_run(friction).summary
        assert not s["unstable"] and s["valid"] and s["mechanics_stopped_at_event"] is None


def _buckling_run(friction=0.0, rebuild="off", **options):
    case = paper("S17").replace(
        **{"network.n": 12, "grains.friction_coefficient": friction, "dem.jitter": 1e-4,
           "run.rebuild": rebuild}
    )  # fmt: skip
    return hmpnm.run(
        case, backend="contact", coupling_every=25, refine_coupling=False,
        backend_options=options,
    )  # fmt: skip


def test_buckling_pack_relaxes_past_its_travel_mark_to_a_new_equilibrium():
    """The frictionless jittered n = 12 lattice (unstable, above) under S17's fluid load
    at event 25: the relaxation goes on past relax_move = 3 radii — its unbalanced
    force falling — to a new equilibrium a grain more than 3 diameters away:
    rearranged and fractured, not unstable.  Stopped at the fixed travel instead
    (relax_progress = 1e-12: no relaxation passes its first mark, the stop before
    issue 22) the same solve is reported unstable at event 25, its grains held."""
    s = _buckling_run().summary
    assert not s["unstable"] and s["rearranged"] and s["fractured"]
    assert s["max_displacement_m"] > 3 * 2e-3
    assert s["mechanics_stopped_at_event"] == 25  # without rebuild: past the travel limits
    assert "grain diameters" in s["mechanics_stopped_reason"]
    fixed = _buckling_run(relax_progress=1e-12).summary
    assert fixed["unstable"] and fixed["unstable_at"][0]["event"] == 25
    assert fixed["unstable_at"][0]["relaxation_moved_radii"] > 3.0
    assert fixed["unstable_at"][0]["relaxation_outcome"] == "flowed"
    assert fixed["max_displacement_m"] == 0.0 and fixed["mechanics_stopped_at_event"] == 25


def test_buckling_pack_followed_by_the_network_runs_to_breakthrough():
    """The same run with [run] rebuild = "triangulation": the lattice's squares fold,
    the network is rebuilt into squares and triangles (≥ 1 rebuild), the mechanics is
    solved at every coupled event to breakthrough, and the run is valid: the two
    grain-travel limits, which a following network does not have, are not applied
    (:func:`~hmpnm.physics.validity.following_limits`), while the same grains held
    to the default limits would have been outside them."""
    from hmpnm.physics.validity import DEFAULT_LIMITS, following_limits, mechanics_reasons

    r = _buckling_run(rebuild="triangulation")
    s, out = r.summary, r.outcome
    assert s["rebuild"]["count"] >= 1 and not out.network.is_lattice
    assert s["mechanics_stopped_at_event"] is None and not s["unstable"]
    assert s["valid"] and s["validity_reasons"] == []
    held = mechanics_reasons(
        radius=r.case.grains.radius_m, domain_size=r.network.side,
        max_overlap=out.max_overlap, max_displacement=out.max_displacement,
        fractured=out.fractured, limits=DEFAULT_LIMITS,
    )  # fmt: skip
    assert held and all(("grain diameters" in w) or ("of the domain" in w) for w in held)
    follow = mechanics_reasons(
        radius=r.case.grains.radius_m, domain_size=r.network.side,
        max_overlap=out.max_overlap, max_displacement=out.max_displacement,
        fractured=out.fractured, limits=following_limits(),
    )  # fmt: skip
    assert follow == [] and out.breakthrough


def test_starved_newton_raises_mechanics_did_not_converge():
    """One Newton iteration, no halving and no relaxation fallback cannot reach
    1e-12·F0 under a 0.2·F0 load."""
    net, spec = scene(8)
    with get("contact")(max_newton=1, max_halvings=0, tol=1e-12, relax_steps=0) as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 0.2))
        with pytest.raises(MechanicsDidNotConverge, match="force tolerance"):
            be.solve()


def test_pack_that_keeps_flowing_under_its_load_is_unstable_with_its_event():
    """S8 at n = 20 on the fixed network (coupled every 25 events): under the fluid
    load of event 25 (inlet grains pushed with ~10 F0) the relaxation carries a
    grain past two 3-radii marks with its unbalanced force still ~F0 (not halving):
    the pack flows.  Reported, never silent: ``unstable`` at event 25 with the
    travel (> 3 radii), "flowed", the mechanics stopped there ("the pack
    lost stability"), the grains held at the confined state, the flow run on.
    (With the network following the grains the pack is followed on:
    tests/test_follow_flowing.py.)"""
    case = paper("S8").replace(**{"network.n": 20})
    r = hmpnm.run(case, backend="contact", coupling_every=25)
    s = r.summary
    at = s["unstable_at"][0]
    assert s["unstable"] and at["event"] == 25 and at["relaxation_outcome"] == "flowed"
    assert at["relaxation_moved_radii"] > 3.0
    assert s["mechanics_stopped_at_event"] == 25 and not s["valid"]
    assert any("lost stability at event 25" in w for w in s["validity_reasons"])
    assert s["max_displacement_m"] == 0.0 and r.outcome.breakthrough
    assert r.outcome.history[-1]["event"] > 25


@pytest.mark.parametrize("factorization", ["cholmod", "superlu"])
def test_a_stalled_relaxation_raises_with_its_history_never_a_verdict(factorization):
    """A solver limit is never a physical outcome.  The n = 8 scene under 0.2·F0 with
    a force tolerance no arithmetic reaches (1e-300·F0) and marks every 50 steps: the
    relaxation brings the unbalanced force from ~1e-3 N to round-off (~1e-15 N) by
    its first mark, then it neither falls nor moves (the tangent positive definite):
    MechanicsDidNotConverge naming the stall, with the marks (step, force N, travel m)
    as its history, not ``unstable``.  The damped dynamics tried from the stall
    (contact_dynamic) stalls too, at its first mark; with ``dynamic_steps = 0`` it
    is not tried."""
    net, spec = scene(8)
    options = dict(max_newton=1, max_halvings=0, tol=1e-300, relax_steps=50)
    for dynamic in (0, 20000):
        with get("contact")(factorization=factorization, dynamic_steps=dynamic, **options) as be:
            be.build(spec)
            be.apply_forces(inlet_load(net, spec, 0.2))
            with pytest.raises(MechanicsDidNotConverge, match="it stalled") as err:
                be.solve()
        hist = err.value.history
        assert [h[0] for h in hist] == [0, 50, 100] + ([100 + MARK_EVERY] if dynamic else [])
        assert hist[0][1] > 1e-4 and hist[1][1] < 1e-12  # it fell by its first mark
        for a, b in itertools.pairwise(hist[1:]):
            assert b[1] >= 0.5 * a[1] and b[2] - a[2] < 0.1 * spec.radius


@pytest.mark.parametrize(
    "bad", [{"relax_windows": 0}, {"relax_move": 0.0}, {"relax_progress": 1.5}]
)
def test_relaxation_settings_out_of_range_are_refused_by_name(bad):
    """relax_windows = 0 would end every relaxation as "marks ran out" before its
    first step: refused at build, naming the settings and their ranges."""
    _, spec = scene(4)
    with get("contact")(**bad) as be:
        ranges = r"relax_progress in \(0, 1\] and relax_windows ≥ 1"
        with pytest.raises(BackendError, match=ranges):
            be.build(spec)
