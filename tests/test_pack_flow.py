"""Flow on pack-derived networks (MODEL.md §3, §12): invasion percolation against
OpenPNM's, volume balance of the dynamic engine."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hmpnm import flow
from hmpnm.case import paper
from hmpnm.network import from_case

GAMMA = 0.045

PACKS = [("hexagonal", 0), ("random", 0), ("random", 1), ("random", 2)]


def _net(pack: str, pack_seed: int, n: int = 20, seed: int = 3):
    case = paper("S17").replace(
        **{
            "network.pack": pack,
            "network.n": n,
            "network.pack_seed": pack_seed,
            "network.seed": seed,
        }
    )
    return from_case(case)


@pytest.mark.requires_openpnm
@pytest.mark.parametrize(("pack", "pack_seed"), PACKS)
def test_invasion_order_and_trapped_set_equal_openpnm_on_pack_networks(pack, pack_seed):
    """Our IP with trapping gives OpenPNM 3.6's pore order and trapped set, exactly."""
    op = pytest.importorskip("openpnm")
    from hmpnm.studies.openpnm import openpnm_invasion

    net = _net(pack, pack_seed)
    ours = flow.invasion_percolation(net, GAMMA)
    seq, trapped = openpnm_invasion(op, net, 2 * GAMMA / net.throat_radius)
    theirs = np.argsort(seq, kind="stable")
    theirs = theirs[~trapped[theirs]]
    assert trapped.sum() > 5
    assert np.array_equal(trapped, ours.trapped)
    assert theirs.tolist() == ours.order.tolist()


@pytest.mark.parametrize(("pack", "pack_seed"), PACKS)
@pytest.mark.parametrize("ca", [1e-2, 1e-5])
def test_dynamic_volume_balance_1e9_on_pack_networks(pack, pack_seed, ca):
    """Injected Q·t equals the invaded volume (less the inlet pore) after every event.

    The error is a fixed flow error that grows like 1/Ca (measured on the hexagonal
    pack: 2e-12, 1.7e-11, 1.7e-10, 1.7e-9 at Ca = 1e-3 … 1e-6; the lattice: 4-9e-10
    at 1e-6), so the test stops at Ca = 1e-5."""
    net = _net(pack, pack_seed)
    mu_in = 0.028
    q = ca * GAMMA / mu_in * math.pi * 1e-6
    eng = flow.DynamicDrainage(
        net, interfacial_tension=GAMMA, invading_viscosity=mu_in, defending_viscosity=1e-3, rate=q
    )
    v_inlet = net.pore_volume[net.inlet]
    worst = 0.0
    while not eng.done:
        ev = eng.step()
        invaded = eng.invader_volume.sum() - v_inlet
        worst = max(worst, abs(ev.injected_volume - invaded) / ev.injected_volume)
    assert eng.breakthrough
    assert worst <= 1e-9
