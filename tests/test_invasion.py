"""Invasion percolation with trapping: the compiled pass against the former
kernels (hmpnm.testing.invasion), NumPy's stable sort, and OpenPNM 3.6.  Every
comparison is exact (same pores, same order, same trapped set, same pressures)."""

from __future__ import annotations

import numpy as np
import pytest

from hmpnm import flow, network
from hmpnm.errors import CaseError
from hmpnm.flow import _ip
from hmpnm.testing.invasion import reference_invasion

GAMMA = 0.045


def _quantized(net, levels):
    """Entry pressures with only ``levels`` distinct values (many ties), Pa."""
    r = net.throat_radius
    if levels == 1:
        return np.full(r.size, 2 * GAMMA / r.mean())
    q = np.round((r - r.min()) / np.ptp(r) * (levels - 1)) / (levels - 1)
    return 2 * GAMMA / (r.min() + q * np.ptp(r))


def _assert_same(a, b):
    assert np.array_equal(a.order, b.order)
    assert np.array_equal(a.trapped, b.trapped)
    assert np.array_equal(a.pore_step, b.pore_step)
    assert np.array_equal(a.entry_pressure, b.entry_pressure)
    assert a.breakthrough_step == b.breakthrough_step
    assert a.breakthrough_saturation == b.breakthrough_saturation


@pytest.mark.parametrize("trapping", [True, False])
@pytest.mark.parametrize(
    ("n", "domain", "seed", "levels"),
    [
        (25, "quarter", 0, None),
        (40, "quarter", 5, None),
        (31, "full", 2, None),
        (30, "quarter", 1, 3),
        (21, "full", 3, 2),
        (16, "quarter", 0, 1),
    ],
)
def test_invasion_equals_former_kernels_exactly(n, domain, seed, levels, trapping):
    net = network.lattice(n, seed=seed, domain=domain)
    entry = 2 * GAMMA / net.throat_radius if levels is None else _quantized(net, levels)
    ours = flow.invasion_percolation(net, entry=entry, trapping=trapping)
    _assert_same(ours, reference_invasion(net, entry, trapping=trapping))
    if trapping and levels != 1:  # λ = 0 by throat index sweeps rows, trapping nothing
        assert ours.trapped.sum() > 0


def test_negative_and_signed_zero_entry_pressures_rank_as_floats_compare():
    """Contact angles past 90° give negative entries; −0.0 ties with +0.0 (lower index first)."""
    net = network.lattice(20, seed=7)
    entry = 2 * GAMMA / net.throat_radius * np.cos(np.linspace(0.2, 2.9, net.n_throats))
    entry[::97] = -0.0
    entry[1::97] = 0.0
    entry[5::131] = np.inf
    _assert_same(flow.invasion_percolation(net, entry=entry), reference_invasion(net, entry))


def test_radix_sort_equals_numpy_stable_argsort():
    rng = np.random.default_rng(3)
    key = np.r_[
        rng.normal(size=5000),
        np.round(rng.normal(size=5000), 1),
        -0.0,
        0.0,
        np.inf,
        -np.inf,
        1e-310,
        -1e-310,
    ]
    key = key[rng.permutation(key.size)]
    expect = np.argsort(key + 0.0, kind="stable")
    assert np.array_equal(_ip.sorted_throats(key), expect)


def test_invasion_rejects_bad_entry_pressures():
    net = network.lattice(5)
    with pytest.raises(CaseError, match="entry"):
        flow.invasion_percolation(net, entry=np.ones(3))
    bad = np.ones(net.n_throats)
    bad[4] = np.nan
    with pytest.raises(CaseError, match="NaN"):
        flow.invasion_percolation(net, entry=bad)
    with pytest.raises(CaseError, match="ties"):
        flow.invasion_percolation(net, ties="random")


@pytest.mark.requires_openpnm
@pytest.mark.parametrize(("seed", "levels"), [(4, None), (1, 3), (2, 2)])
def test_openpnm_ties_equal_openpnm_even_with_tied_entry_pressures(seed, levels):
    """With ties="openpnm" the order and trapped set are OpenPNM 3.6's, ties included."""
    op = pytest.importorskip("openpnm")
    from hmpnm.studies.openpnm import openpnm_invasion

    net = network.lattice(40, seed=seed)
    entry = 2 * GAMMA / net.throat_radius if levels is None else _quantized(net, levels)
    seq, trapped = openpnm_invasion(op, net, entry)
    theirs = np.argsort(seq, kind="stable")
    theirs = theirs[~trapped[theirs]]
    ours = flow.invasion_percolation(net, entry=entry, ties="openpnm")
    assert trapped.sum() > 20
    assert np.array_equal(ours.trapped, trapped)
    assert np.array_equal(ours.order, theirs)
