"""Dimensionless numbers (MODEL.md §8) against the paper's Tables 1–2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hmpnm.case import paper, paper_ids, paper_table
from hmpnm.physics import dimensionless as dl


@pytest.fixture(scope="module")
def ours():
    return dl.table([paper(i) for i in paper_ids()])


def test_printed_ratios_match_paper_within_half_a_percent(ours):
    """All 200 printed ratios (4 per case, S1–S50) within 0.5 % of the paper's (the
    README's and docs/report.md's claim)."""
    ref = paper_table()
    assert list(ours.index) == paper_ids()
    checked = 0
    for name in dl.PRINTED_RATIOS:
        rel = np.abs(ours[name].to_numpy() / ref.loc[ours.index, name].to_numpy() - 1.0)
        worst = ours.index[int(np.argmax(rel))]
        assert rel.max() < 0.005, f"{name}: {worst} off by {100 * rel.max():.2f}%"
        checked += rel.size
    assert checked == 200


def test_s1_by_hand():
    """S1 computed here from the formulas, independently of the module."""
    a, gamma, mu, q, estar, sig = 1e-3, 5e-3, 1e-5, 1e-6, 5e5, 25e3
    v = q / (math.pi * a * a)
    pfrac = math.sqrt(gamma * 2 * estar / (2 * a)) + sig
    n = dl.numbers(paper("S1"))
    assert n["Fv_over_Fsk"] == pytest.approx(
        6 * math.pi * mu * a * v / (4 * a * a * sig), rel=1e-12
    )
    assert n["Fc_over_Fsk"] == pytest.approx(math.pi * a * gamma / (4 * a * a * sig), rel=1e-12)
    assert n["Pc_over_Pfrac"] == pytest.approx((4 * gamma / a) / pfrac, rel=1e-12)
    assert n["Pv_over_Pfrac"] == pytest.approx((6 * mu * v / a) / pfrac, rel=1e-12)
    assert n["Ca"] == pytest.approx(mu * v / gamma, rel=1e-12)
    assert n["M"] == pytest.approx(0.01, rel=1e-12)


def test_medium_stiffness_convention_differs_and_matches_formula():
    case = paper("S17")
    n = dl.numbers(case, stiffness_convention="medium")
    h0 = n["h0_m"]
    assert h0 == pytest.approx(7.7e-5, rel=0.01)  # MODEL.md §7: h0 ≈ 0.077 mm
    e_medium = 5e5 * math.sqrt(h0 / 2e-3)
    assert n["E_Pa"] == pytest.approx(e_medium, rel=1e-12)
    assert dl.numbers(case)["E_Pa"] == pytest.approx(1e6, rel=1e-12)


def test_skeletal_force_equals_hertz_force_at_h0():
    """Fsk = 4a²σ' is the Hertz force at the initial contraction (paper §3.2)."""
    from hmpnm.physics import hertz_force

    for cid in ("S1", "S17", "S48"):
        n = dl.numbers(paper(cid))
        g = paper(cid).grains
        f = hertz_force(n["h0_m"], g.effective_modulus_Pa, g.radius_m)
        fsk = 4 * g.radius_m**2 * g.confining_stress_Pa  # from the inputs alone
        assert n["Fsk_N"] == pytest.approx(fsk, rel=1e-12)
        assert float(f) == pytest.approx(fsk, rel=1e-12)


def test_tau1_needs_permeability():
    case = paper("S17")
    assert math.isnan(dl.numbers(case)["tau1"])
    k = 1e-8
    n = dl.numbers(case, permeability=k)
    v = 1e-6 / (math.pi * 1e-3**2)  # Q / (π a²) of S17, m/s
    assert n["V_m_per_s"] == pytest.approx(v, rel=1e-12)
    assert n["tau1"] == pytest.approx(0.028 * 2e-3 * v / (1e6 * k), rel=1e-12)


def test_modified_capillary_number_and_nf_formulas():
    assert dl.modified_capillary_number(1e-3, 50, 0.3) == pytest.approx(1e-3 * 50 * 0.91 / 0.3)
    assert dl.modified_capillary_number(1e-3, 50, 0.0) == math.inf
    nf = dl.fracturing_number(0.045, 0.3, 5e5, 1e-3, 7.7e-5)
    assert nf == pytest.approx(math.sqrt(0.09) / (0.3 * 5e5 * math.sqrt(7.7e-8)), rel=1e-12)


@pytest.mark.parametrize(
    ("pc", "pv", "expected"),
    [
        (1e-4, 1e-6, "none"),
        (0.2, 1e-6, "capillary-induced"),
        (1e-4, 0.05, "drag-driven"),
        (0.2, 0.05, "mixed"),
        (0.1, 0.01, "mixed"),  # bounds are inclusive
        (0.0999, 0.0099, "none"),
    ],
)
def test_regime_classification_default_bounds(pc, pv, expected):
    assert dl.classify_regime(pc, pv) == expected


def test_regime_bounds_are_parameters():
    assert dl.classify_regime(0.02, 1e-6) == "none"
    assert dl.classify_regime(0.02, 1e-6, capillary_bound=0.01) == "capillary-induced"
    assert dl.classify_regime(1e-4, 1e-3, drag_bound=1e-3) == "drag-driven"


def test_paper_map_regimes_of_known_cases(ours):
    """S8 (Pv/Pfrac = 0.2) and S16 (0.0107) are drag-driven; S47 is none."""
    assert ours.loc["S8", "regime"] == "drag-driven"
    assert ours.loc["S16", "regime"] == "drag-driven"
    assert ours.loc["S47", "regime"] == "none"


def test_dimensionless_numbers_use_the_packs_mean_grain_radius():
    # Pc = 4γ/a and Pv = 6μV/a with V = Q/(πa²): on a random pack of radii uniform in
    # [0.5a, 1.0a] the mean radius is 0.75a; on equal grains (and the default
    # symmetric range [0.8a, 1.2a]) it is a, and the numbers are the lattice's exactly.
    base = paper("S17")
    square = dl.numbers(base)
    for pack in ("hexagonal", "random"):
        assert dl.numbers(base.replace(**{"network.pack": pack})) == square
    small = base.replace(
        **{"network.pack": "random", "network.radius_min_fraction": 0.5,
           "network.radius_max_fraction": 1.0}
    )  # fmt: skip
    got = dl.numbers(small)
    a = 0.75 * base.grains.radius_m
    gamma = base.fluids.interfacial_tension_N_per_m
    mu = base.fluids.invading_viscosity_Pa_s
    v = base.injection.rate_m3_per_s / (math.pi * a**2)
    assert got["Pc_Pa"] == pytest.approx(4 * gamma / a, rel=1e-14)
    assert got["Pv_Pa"] == pytest.approx(6 * mu * v / a, rel=1e-14)
    assert got["V_m_per_s"] == pytest.approx(v, rel=1e-14)
