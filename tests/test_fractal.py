"""The IP mass-dimension estimators (hmpnm.studies.fractal) on sets whose dimension is
known exactly, their ± on samples of known scatter, and the rows' verdicts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hmpnm import network as nw
from hmpnm.errors import CaseError
from hmpnm.flow import invasion_percolation
from hmpnm.studies import fractal as fr


def carpet(k: int) -> np.ndarray:
    """Sites of the Sierpinski carpet of side 3^k (8^k of them)."""
    c = np.ones((1, 1), bool)
    for _ in range(k):
        c = np.block([[c, c, c], [c, np.zeros_like(c), c], [c, c, c]])
    return np.argwhere(c).astype(float)


def gasket(k: int) -> np.ndarray:
    """Sites of Pascal's triangle mod 2 over 2^k rows (3^k of them)."""
    rows = [np.array([1], dtype=np.int64)]
    for _ in range(2**k - 1):
        r = rows[-1]
        rows.append((np.r_[r, 0] + np.r_[0, r]) % 2)
    return np.array([(i, j) for i, r in enumerate(rows) for j in np.flatnonzero(r)], float)


def twice(values):
    return [[v, v] for v in values]  # a deterministic set: two identical samples


def test_whole_mass_of_square_line_carpet_and_gasket_gives_their_dimensions():
    ls = [2**k + 1 for k in range(4, 9)]
    for mass, d in ((lambda L: L * L, 2.0), (lambda L: L, 1.0)):
        fit = fr.fit_exponent(ls, twice([math.log(mass(L)) for L in ls]))
        assert fit.exponent == pytest.approx(d, abs=1e-12)
    ks = range(1, 6)
    fit = fr.fit_exponent([3**k for k in ks], twice([math.log(len(carpet(k))) for k in ks]))
    assert fit.exponent == pytest.approx(math.log(8) / math.log(3), abs=1e-12)
    fit = fr.fit_exponent([2**k for k in ks], twice([math.log(len(gasket(k))) for k in ks]))
    assert fit.exponent == pytest.approx(math.log(3) / math.log(2), abs=1e-12)


def test_mass_within_a_quarter_of_the_side_of_a_disc_and_a_carpet():
    # A filled disc of diameter L: π (L/4)² sites within L/4 (Gauss's circle problem:
    # an error of O(L/4)); the carpet's local slope from 3^5 to 3^6 approaches
    # ln 8 / ln 3 = 1.8928 (log-periodic at small k: its central hole is L/3 wide).
    ls = [65, 129, 257, 513]
    logs = []
    for L in ls:
        g = np.argwhere(np.ones((L, L), bool)).astype(float) - (L - 1) / 2
        logs.append(math.log(fr.mass_within(g[np.hypot(*g.T) <= L / 2], np.zeros(2), L / 4)))
    assert fr.fit_exponent(ls, twice(logs)).exponent == pytest.approx(2.0, abs=0.005)
    ks = (5, 6)
    logs = [math.log(fr.mass_within(carpet(k), np.full(2, (3**k - 1) / 2), 3**k / 4)) for k in ks]
    local = fr.fit_exponent([3**k for k in ks], twice(logs)).local_exponents()
    assert local[0] == pytest.approx(math.log(8) / math.log(3), abs=0.01)
    line = np.column_stack([np.arange(-60, 61), np.zeros(121)]).astype(float)
    assert fr.mass_within(line, np.zeros(2), 30.0) == 61


def test_the_fits_standard_error_covers_the_true_exponent_68_percent_of_the_time():
    # ln M = 1.82 ln L + noise of sd 0.4 (the seed scatter IP shows), 40 samples per
    # size: over 400 repetitions |D − 1.82| ≤ ± should hold in 68 % (binomial sd 2.3 %).
    rng = np.random.default_rng(0)
    ls = np.array([65, 129, 257, 513, 1025])
    hits = 0
    for _ in range(400):
        samples = [1.82 * math.log(L) + 0.4 * rng.standard_normal(40) for L in ls]
        fit = fr.fit_exponent(ls, samples)
        hits += abs(fit.exponent - 1.82) <= fit.stderr
    assert 0.62 <= hits / 400 <= 0.74
    # and the ± has the size the scatter implies: 0.4 / √(40 Σ (ln L − mean)²)
    x = np.log(ls)
    assert fit.stderr == pytest.approx(0.4 / math.sqrt(40 * np.sum((x - x.mean()) ** 2)), rel=0.35)


def test_fit_refuses_fewer_than_two_sizes_or_samples():

    with pytest.raises(CaseError, match="two sizes"):
        fr.fit_exponent([10], [[1.0, 2.0]])
    with pytest.raises(CaseError, match="two samples"):
        fr.fit_exponent([10, 20], [[1.0], [2.0, 3.0]])


def test_throat_radii_redrawn_on_one_pack_are_the_networks_of_that_seed():
    from hmpnm.case import paper
    from hmpnm.studies.on_pack import OnPack

    net = nw.lattice(n=15, domain="full", seed=0)
    for seed in (1, 4):
        ref = nw.lattice(n=15, domain="full", seed=seed).throat_radius
        assert np.array_equal(fr.throat_radius(net, seed), ref)
    on = OnPack.from_sets({"network.pack": "random"})
    case = on.case(paper("S17").replace(**{"network.n": 9, "network.domain": "full"}), seed=1)
    other = nw.from_case(case.replace(**{"network.seed": 5})).throat_radius
    assert np.array_equal(fr.throat_radius(nw.from_case(case), 5), other)


def test_breakthrough_masses_count_the_ip_cluster_of_each_seed():
    net = nw.lattice(n=21, domain="full", seed=0)
    m = fr.breakthrough_masses(net, [2, 3], trapping=False)
    for k, seed in enumerate((2, 3)):
        own = nw.lattice(n=21, domain="full", seed=seed)
        pores = invasion_percolation(own, trapping=False).pores_until_breakthrough()
        assert m.total[k] == pores.size
        r = np.hypot(*(own.pore_coords[pores] - own.pore_coords[own.inlet]).T)
        assert m.within[k] == np.count_nonzero(r <= 21 * own.spacing / 4)
    with pytest.raises(CaseError, match="full"):
        fr.breakthrough_masses(nw.lattice(n=8), [0], trapping=True)


def test_rows_pass_within_0_03_of_the_reference_and_fail_outside(monkeypatch):
    # Clusters that grow like L^1.83 exactly (spread ±10 % over the seeds): within 0.03
    # of 1.82 (trapping), 0.066 from 91/48 (no trapping).
    def power_law(net, seeds, trapping, disorder=0.3):
        spread = np.linspace(0.9, 1.1, len(seeds))
        m = np.rint(net.n**1.83 * spread).astype(np.int64)
        return fr.BreakthroughMasses(total=m, within=np.rint(m / 3).astype(np.int64))

    monkeypatch.setattr(fr, "breakthrough_masses", power_law)
    rows, data = fr.dimension_rows((101, 201, 401), (4, 4, 4))
    status = {(d["estimator"], d["trapping"]): r.status for r, d in zip(rows, data, strict=True)}
    assert status == {
        ("M(L)", True): "pass",
        ("M(r ≤ L/4)", True): "pass",
        ("M(L)", False): "fail",
        ("M(r ≤ L/4)", False): "fail",
    }
    assert all(d["D"] == pytest.approx(1.83, abs=2e-4) for d in data)
    assert "D = 1.830 ±" in rows[0].measured and "L = 101–401" in rows[0].measured
