"""random_pack: a random polydisperse disk pack compressed by four rigid frictionless
walls to σ' with the Hertz law, in equilibrium (MODEL.md §12).

Every check recomputes what it tests from the positions and radii alone (all pairs,
numpy), with the law F = (4/3) E* √R* δ^{3/2}, R* = a_i a_j/(a_i + a_j) between grains
and R* = a_i against a wall, and T = 2·a_max."""

from __future__ import annotations

import math

import numpy as np
import pytest

import hmpnm.packs._rattlers as rattlers_module
import hmpnm.packs._relax as relax_module
from hmpnm.errors import CaseError, MechanicsDidNotConverge
from hmpnm.packs.random import WALLS, random_pack

# the paper's defaults: a = 1 mm, radii in [0.8a, 1.2a], E* = 500 kPa, σ' = 2.5 kPa
GOOD = {
    "n_grains": 300,
    "radius_min_m": 0.8e-3,
    "radius_max_m": 1.2e-3,
    "confining_stress_Pa": 2.5e3,
    "effective_modulus_Pa": 5e5,
    "seed": 0,
}
STRESS_TOL = 1e-2  # each wall's stress within 1 % of σ'
FORCE_TOL = 1e-6  # largest net force on a non-rattler / mean contact force


@pytest.fixture(scope="module")
def pack():
    return random_pack(**GOOD)


def hertz(delta, r_star, e_star):
    """(4/3) E* √R* δ^{3/2} for δ > 0, else 0 (N)."""
    return (4.0 / 3.0) * e_star * np.sqrt(r_star) * np.maximum(delta, 0.0) ** 1.5


def all_pairs(p):
    """Every pair i < j: indices, overlap δ (m), unit normal i → j."""
    x, a = p.positions, p.radii
    i, j = np.triu_indices(x.shape[0], k=1)
    d = x[j] - x[i]
    r = np.linalg.norm(d, axis=1)
    return i, j, a[i] + a[j] - r, d / r[:, None]


def wall_overlap(p):
    """(N, 4) overlaps with the walls left, right, bottom, top (m)."""
    (lx, ly), x, a = p.box, p.positions, p.radii
    return np.stack([a - x[:, 0], a - (lx - x[:, 0]), a - x[:, 1], a - (ly - x[:, 1])], axis=1)


def test_same_seed_same_pack_bit_for_bit_other_seed_differs():
    kw = {**GOOD, "n_grains": 120}
    p1, p2, p3 = random_pack(**kw), random_pack(**kw), random_pack(**{**kw, "seed": 1})
    for name in ("positions", "radii", "contacts", "overlaps", "contact_forces", "rattlers"):
        assert np.array_equal(getattr(p1, name), getattr(p2, name)), name
    assert p1.box == p2.box and p1.wall_stress_Pa == p2.wall_stress_Pa
    assert p1.iterations == p2.iterations
    assert not np.array_equal(p1.radii, p3.radii)
    assert not np.allclose(p1.positions, p3.positions)


def test_radii_uniform_in_range_from_the_seeded_generator(pack):
    expected = np.random.default_rng(GOOD["seed"]).uniform(0.8e-3, 1.2e-3, GOOD["n_grains"])
    assert np.array_equal(pack.radii, expected)
    assert pack.radii.min() >= 0.8e-3 and pack.radii.max() <= 1.2e-3
    assert pack.thickness_m == 2 * 1.2e-3


def test_wall_stress_within_one_percent_of_sigma_on_each_wall(pack):
    """σ_wall = Σ F(wall contacts) / (wall length × T), recomputed, within 1 % of σ'."""
    lx, ly = pack.box
    w = wall_overlap(pack)
    f = hertz(w, pack.radii[:, None], GOOD["effective_modulus_Pa"])
    lengths = [ly, ly, lx, lx]
    for k, name in enumerate(WALLS):
        stress = f[:, k].sum() / (lengths[k] * pack.thickness_m)
        assert abs(stress / GOOD["confining_stress_Pa"] - 1) <= STRESS_TOL, name
        assert stress == pytest.approx(pack.wall_stress_Pa[name], rel=1e-12)
        wc = pack.wall_contacts[name]
        assert np.array_equal(wc.grains, np.flatnonzero(w[:, k] > 0))
        np.testing.assert_allclose(wc.forces_N, f[wc.grains, k], rtol=1e-12)


def test_equilibrium_every_non_rattler_below_tolerance_recomputed(pack):
    """Net Hertz force (grains + walls) on each non-rattler < 1e-6 × mean contact force;
    the returned contacts, overlaps and forces are those of the positions."""
    e_star = GOOD["effective_modulus_Pa"]
    a = pack.radii
    i, j, delta, nv = all_pairs(pack)
    on = delta > 0
    i, j, delta, nv = i[on], j[on], delta[on], nv[on]
    np.testing.assert_array_equal(pack.contacts, np.stack([i, j], axis=1))
    np.testing.assert_allclose(pack.overlaps, delta, rtol=1e-12)
    f = hertz(delta, a[i] * a[j] / (a[i] + a[j]), e_star)
    np.testing.assert_allclose(pack.contact_forces, f, rtol=1e-10)
    net = np.zeros_like(pack.positions)
    np.add.at(net, j, f[:, None] * nv)
    np.add.at(net, i, -f[:, None] * nv)
    fw = hertz(wall_overlap(pack), a[:, None], e_star)
    net[:, 0] += fw[:, 0] - fw[:, 1]
    net[:, 1] += fw[:, 2] - fw[:, 3]
    worst = np.linalg.norm(net[~pack.rattlers], axis=1).max()
    assert worst < FORCE_TOL * f.mean()
    assert pack.mean_contact_force_N == pytest.approx(f.mean(), rel=1e-12)
    assert pack.max_unbalanced_N == pytest.approx(worst, rel=1e-3, abs=1e-6 * FORCE_TOL * f.mean())


def test_rattlers_overlap_nothing_and_the_rest_have_three_contacts(pack):
    """Rattlers (fewer than d + 1 = 3 contacts, walls counted) touch no grain or wall;
    every other grain has at least 3 contacts."""
    i, j, delta, _ = all_pairs(pack)
    n = pack.radii.size
    w = wall_overlap(pack)
    r = pack.rattlers
    assert not (delta[r[i] | r[j]] > 0).any()
    assert not (w[r] > 0).any()
    on = delta > 0
    count = np.bincount(i[on], minlength=n) + np.bincount(j[on], minlength=n)
    count += np.count_nonzero(w > 0, axis=1)
    assert (count[~r] >= 3).all()


def test_packing_fraction_and_coordination_plausible_and_at_least_isostatic(pack):
    """2-D frictionless polydisperse disks jam at φ_J ≈ 0.84 with z_J = 2d = 4
    (O'Hern, Silbert, Liu & Nagel, PRE 68, 011306, 2003); compressed, z − 4 ∝
    (φ − φ_J)^{1/2} and φ rises with the overlap (here ~7 % of a, φ ≈ 0.90). Walls
    loosen a small pack (φ ≥ 0.78) and take contacts from the grain–grain count
    (z ≥ 3.4 at a few hundred grains). A stable frictionless pack has at least as
    many contacts as degrees of freedom: N_contacts (grain + wall) ≥ 2 N_non-rattlers."""
    assert 0.78 <= pack.packing_fraction <= 0.93
    assert 3.4 <= pack.coordination <= 6.0
    live = int(np.count_nonzero(~pack.rattlers))
    n_wall = sum(wc.grains.size for wc in pack.wall_contacts.values())
    assert pack.contacts.shape[0] + n_wall >= 2 * live
    assert pack.coordination == pytest.approx(2 * pack.contacts.shape[0] / live)


def test_stiff_grains_tiny_overlaps_converge():
    """E* = 50 MPa (overlaps ~0.4 % of a): same tolerances, φ near φ_J ≈ 0.84."""
    p = random_pack(**{**GOOD, "n_grains": 150, "effective_modulus_Pa": 5e7})
    for s in p.wall_stress_Pa.values():
        assert abs(s / GOOD["confining_stress_Pa"] - 1) <= STRESS_TOL
    assert p.max_unbalanced_N < FORCE_TOL * p.mean_contact_force_N
    assert np.mean(p.overlaps) / 1e-3 < 0.01
    assert 0.76 <= p.packing_fraction <= 0.86


def test_aspect_sets_the_box_shape():
    p = random_pack(**{**GOOD, "n_grains": 150, "aspect": 2.0})
    assert p.box[0] / p.box[1] == pytest.approx(2.0, rel=0.1)
    for s in p.wall_stress_Pa.values():
        assert abs(s / GOOD["confining_stress_Pa"] - 1) <= STRESS_TOL


BAD = [
    ({"n_grains": 3}, "n_grains"),
    ({"n_grains": 10**8}, "n_grains"),
    ({"n_grains": 10.5}, "n_grains"),
    ({"n_grains": True}, "n_grains"),
    ({"radius_min_m": 0.0}, "radius_min_m"),
    ({"radius_min_m": -1e-3}, "radius_min_m"),
    ({"radius_min_m": math.nan}, "radius_min_m"),
    ({"radius_max_m": 0.5e-3}, "radius_max_m"),
    ({"radius_max_m": math.inf}, "radius_max_m"),
    ({"confining_stress_Pa": 0.0}, "confining_stress_Pa"),
    ({"confining_stress_Pa": -1.0}, "confining_stress_Pa"),
    ({"confining_stress_Pa": math.nan}, "confining_stress_Pa"),
    ({"confining_stress_Pa": 1e6}, "confining_stress_Pa"),  # σ'/E* = 2: no packing forms
    ({"effective_modulus_Pa": 0.0}, "effective_modulus_Pa"),
    ({"effective_modulus_Pa": math.nan}, "effective_modulus_Pa"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
    ({"aspect": 0.0}, "aspect"),
    ({"aspect": math.nan}, "aspect"),
    ({"force_tol": 0.0}, "force_tol"),
]


@pytest.mark.parametrize(("change", "field"), BAD)
def test_bad_input_refused_in_one_line_naming_field_and_range(change, field):
    with pytest.raises(CaseError) as info:
        random_pack(**{**GOOD, **change})
    msg = str(info.value)
    assert "\n" not in msg
    assert f"{field} = " in msg and "allowed range" in msg


def test_no_equilibrium_raises_named_error(monkeypatch):
    """If Newton never converges the pack is refused, not returned unconverged."""
    monkeypatch.setattr(relax_module, "newton", lambda ent, x, box, *a, **k: (x, box, 0, False))
    with pytest.raises(MechanicsDidNotConverge, match="no equilibrium"):
        random_pack(**{**GOOD, "n_grains": 40})


def test_rattler_pressed_between_two_opposite_grains_is_moved_aside():
    """A grain squeezed between two opposite neighbours (an unstable strut: the overlap
    pushes cancel) is moved sideways to where it overlaps nothing; the others stay."""
    x = np.array([[5.0, 5.0], [8.96, 5.0], [6.98, 5.0]])
    radii = np.ones(3)
    box = np.array([20.0, 20.0])
    rattler = np.array([False, False, True])
    moved, ok = rattlers_module.clear_rattlers(x, radii, box, rattler, gap=1e-10, max_move=0.4)
    assert ok
    assert np.array_equal(moved[:2], x[:2])
    assert (np.linalg.norm(moved[2] - moved[:2], axis=1) >= 2.0).all()
    assert np.linalg.norm(moved[2] - x[2]) <= 0.4


def test_seed_9_strut_regression_converges():
    """Seed 9 at 300 grains once ended with such a strut and no equilibrium."""
    p = random_pack(**{**GOOD, "seed": 9})
    assert p.max_unbalanced_N < FORCE_TOL * p.mean_contact_force_N


# from 441 grains, seed 0, E*/σ' = 2·10⁴ after the sweeps: grain 0 (a rattler) is a strut
# between grain 9 and grain 2, a rattler caged by grains 1 and 4
JAMMED_X = np.array([
    [7.080945, 5.13373], [3.886983, 7.225342], [5.082503, 5.50017], [6.260551, 3.0],
    [4.451892, 3.853867], [6.211698, 7.325807], [8.370826, 3.128256], [8.402251, 6.960193],
    [3.0, 5.132852], [9.299701, 4.97261],
])  # fmt: skip
JAMMED_R = np.array([
    1.125308, 1.192478, 0.906452, 1.152039, 0.856499, 1.14075, 0.969643, 1.0867, 1.086367,
    1.09929,
])  # fmt: skip


def test_two_rattlers_that_block_each_other_are_moved_together(monkeypatch):
    """Neither of two jammed rattlers has room while the other is held; both are
    moved at once (a few 1e-5 a) to where they overlap nothing; the others stay."""
    box = np.array([13.0, 11.0])
    rattler = np.isin(np.arange(10), [0, 2])
    moved, ok = rattlers_module.clear_rattlers(
        JAMMED_X, JAMMED_R, box, rattler, gap=1e-10, max_move=0.4
    )
    assert ok
    assert np.array_equal(moved[~rattler], JAMMED_X[~rattler])
    for i in (0, 2):
        d = np.linalg.norm(moved - moved[i], axis=1)
        reach = JAMMED_R + JAMMED_R[i]
        assert (np.delete(d - reach, i) > 0.5e-10).all()
        assert np.linalg.norm(moved[i] - JAMMED_X[i]) <= 0.4
    # one grain at a time cannot: that is what the joint move is for
    monkeypatch.setattr(rattlers_module, "_spread", lambda x, *a, **k: (x, False))
    assert not rattlers_module.clear_rattlers(
        JAMMED_X, JAMMED_R, box, rattler, gap=1e-10, max_move=0.4
    )[1]


def test_jammed_rattler_pair_regression_converges():
    """441 grains, seed 0, E*/σ' = 2·10⁴ (the paper's S19 and S43 at n = 20) ended with
    that pair and no equilibrium."""
    p = random_pack(**{**GOOD, "n_grains": 441, "effective_modulus_Pa": 5e7})
    assert p.max_unbalanced_N < FORCE_TOL * p.mean_contact_force_N
