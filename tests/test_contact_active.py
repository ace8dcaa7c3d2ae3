"""contact's active-set Newton, the stalled relaxation's last try (contact_active):
a frozen stick/slide set in the contact law, and an equilibrium found where the
pseudo-transient steps chatter at the Coulomb cap."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import assert_equilibrium_of_the_reference_law, stalling

from hmpnm.backends.contact_law import SLIDE, contact_state, generalized_forces
from hmpnm.errors import MechanicsDidNotConverge
from hmpnm.physics.contact import hertz_force, mindlin_shear_modulus, mindlin_stiffness

A, E_STAR, NU, MU = 1e-3, 5e5, 0.3, 0.5


def _state(x, phi, d_ref, s_ref, sign=None, tangent=False):
    return contact_state(
        x, phi, np.array([0]), np.array([1]), d_ref, np.zeros(1), np.array([s_ref]),
        radius=A, modulus=E_STAR, shear_modulus=mindlin_shear_modulus(E_STAR, NU),
        friction=MU, tangent=tangent, slide_sign=sign,
    )  # fmt: skip


def _pair(delta, shift, angle=0.3):
    n = np.array([np.cos(angle), np.sin(angle)])
    t = np.array([-n[1], n[0]])
    d = (2 * A - delta) * n
    return np.array([[0.0, 0.0], d + shift * t]), np.zeros(2), d[None, :]


@pytest.mark.parametrize("shift", [0.05, 3.0], ids=["stick", "slide"])
def test_the_coulomb_tests_own_set_given_as_frozen_gives_the_same_contact_bit_for_bit(shift):
    """slide_sign equal to the set the Coulomb test picks changes nothing: forces,
    history, status and tangent identical (0 difference)."""
    delta = 7e-5
    kt = float(mindlin_stiffness(delta, E_STAR, NU, A))
    fn = float(hertz_force(delta, E_STAR, A))
    x, phi, d_ref = _pair(delta, shift * MU * fn / kt)
    s_ref = 0.3 * MU * fn / kt
    free = _state(x, phi, d_ref, s_ref, tangent=True)
    sign = np.where(free["status"] == SLIDE, np.sign(free["s"]), 0.0)
    fixed = _state(x, phi, d_ref, s_ref, sign=sign, tangent=True)
    for key in ("fn", "ft", "s", "status", "J"):
        assert np.array_equal(free[key], fixed[key]), key
    assert (free["status"][0] == SLIDE) == (shift > 1.0)


def test_a_frozen_slide_carries_minus_sigma_mu_fn_and_its_tangent_is_the_force_gradient_1e_6():
    """A sticking contact forced to slide with σ = −1: Ft = μ Fn to 1e-12 (the cap,
    whatever the spring would carry), and the 6×6 tangent of that frozen law against
    central differences within 1e-6 of its largest entry."""
    delta = 7e-5
    kt = float(mindlin_stiffness(delta, E_STAR, NU, A))
    fn = float(hertz_force(delta, E_STAR, A))
    x, phi, d_ref = _pair(delta, 0.05 * MU * fn / kt)
    sign = np.array([-1.0])
    st = _state(x, phi, d_ref, 0.0, sign=sign, tangent=True)
    assert st["status"][0] == SLIDE
    assert st["ft"][0] == pytest.approx(MU * st["fn"][0], rel=1e-12)
    q0 = np.column_stack([x, phi]).ravel()

    def forces(q):
        q = q.reshape(2, 3)
        s = _state(q[:, :2].copy(), q[:, 2].copy(), d_ref, 0.0, sign=sign)
        return generalized_forces(s, np.array([0]), np.array([1]), 2).ravel()

    h = 1e-11
    fd = np.column_stack([(forces(q0 + h * e) - forces(q0 - h * e)) / (2 * h) for e in np.eye(6)])
    jac = st["J"][0]
    assert np.abs(jac - fd).max() <= 1e-6 * np.abs(jac).max()


def test_a_relaxation_stalled_at_the_coulomb_cap_is_settled_by_the_active_set_to_1e_6_f0():
    """Under 2·F0 the relaxation stalls at step 5 (unbalanced force ~1.6e-3 N, grains
    sliding); the active-set Newton from there takes it to an equilibrium: the solve
    converges, counts one settled stall, and the unbalanced force recomputed by the
    reference contact law (numpy, not the compiled kernel the solver tests) from the
    committed state is below the tolerance 1e-6·F0 on every free DOF, with contacts
    at the Coulomb cap and none above it (|Ft| ≤ μFn (1 + 1e-12))."""
    be, spec, f = stalling(2.0, 5)
    try:
        info = be.solve()
        assert info.converged and not info.unstable
        assert info.details["stalls_settled"] == 1 and info.details["relaxations"] == 1
        assert be.dynamic_steps_taken == 0  # the active set settled it
        assert_equilibrium_of_the_reference_law(be, spec, f, 1e-6)
    finally:
        be.__exit__(None, None, None)


def test_a_stall_the_active_set_cannot_settle_still_raises_never_a_verdict():
    """Under 2·F0 marked every 3 steps the stall lies where the active set finds no
    equilibrium within 0.1 radii: with the damped dynamics off (``dynamic_steps`` =
    0; contact_dynamic settles it, tests/test_contact_dynamic.py),
    MechanicsDidNotConverge naming the stall, with the marks; nothing counted as
    settled."""
    be, _, _ = stalling(2.0, 3)
    try:
        with pytest.raises(MechanicsDidNotConverge, match="it stalled") as err:
            be.solve()
        assert be.stalls_settled == 0
    finally:
        be.__exit__(None, None, None)
    assert [h[0] for h in err.value.history] == [0, 3]


def test_with_active_set_off_the_same_stall_raises_as_before():
    """``active_set = False`` (the landed behaviour): the stall the active set settles
    under 2·F0 at step 5 raises MechanicsDidNotConverge naming it."""
    be, _, _ = stalling(2.0, 5, active_set=False)
    try:
        with pytest.raises(MechanicsDidNotConverge, match="it stalled"):
            be.solve()
    finally:
        be.__exit__(None, None, None)


@pytest.mark.parametrize("c_floor", [0.0, 1.0], ids=["plain", "off-a-saddle"])
def test_the_active_set_is_tried_where_a_plain_relaxation_stalls_not_on_the_way_off_a_saddle(
    c_floor, monkeypatch
):
    """On the way off a saddle (a shift floor c_floor > 0) Newton would climb back up
    to the saddle, so a stall there is judged as it stands; a plain relaxation's
    stall tries the active set first, seeded with the set of its last step."""
    from hmpnm.backends.contact_active import ContactActiveSet

    seen = []

    def spy(self, load, refs, x, phi, seed):
        seen.append(len(seed) == len(self._ci))
        return None

    monkeypatch.setattr(ContactActiveSet, "_active_set", spy)
    be, _, _ = stalling(2.0, 5)
    try:
        out = be._relax(be._f_new, be._refs(), be._x, be._phi, c_floor=c_floor)
        assert not out.converged and be._relax_outcome == "stalled"
    finally:
        be.__exit__(None, None, None)
    assert seen == ([True] if c_floor == 0.0 else [])
