"""Trapping in the dynamic engine does not depend on a pore's number of neighbours:
a defending cluster cut off behind any neighbour is trapped (MODEL.md §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay

from hmpnm import flow
from hmpnm.network import Network
from hmpnm.testing import ReferenceDrainage, reference_invasion

GAMMA = 0.045
MU = 1e-3


def _network(coords, conns, radius, inlet, outlets, volume=1e-9) -> Network:
    """A general (non-lattice) network; the lattice-only fields are placeholders."""
    coords = np.asarray(coords, dtype=float)
    conns = np.asarray(conns, dtype=np.int64)
    n_p, n_t = coords.shape[0], conns.shape[0]
    length = np.hypot(*(coords[conns[:, 0]] - coords[conns[:, 1]]).T)
    out = np.zeros(n_p, dtype=bool)
    out[list(outlets)] = True
    return Network(
        n=n_p,
        domain="full",
        grain_radius=1e-3,
        spacing=float(length.mean()),
        pore_coords=coords,
        throat_conns=conns,
        throat_radius=np.asarray(radius, dtype=float),
        throat_length=length,
        throat_share=np.ones(n_t),
        pore_volume=np.full(n_p, volume),
        inlet=int(inlet),
        outlets=out,
        particle_coords=np.zeros((1, 2)),
        throat_particles=np.zeros((n_t, 2), dtype=np.int64),
        throat_axis=np.zeros(n_t, dtype=np.int64),
        pore_particles=np.zeros((n_p, 4), dtype=np.int64),
        particle_fixed=np.zeros((1, 2), dtype=bool),
        pore_share=np.ones(n_p),
    )


def _kw(ca: float) -> dict:
    rate = ca * GAMMA / MU * math.pi * 1e-6  # Ca = μ Q / (γ π a²), a = 1 mm
    return dict(interfacial_tension=GAMMA, invading_viscosity=MU, defending_viscosity=MU, rate=rate)


def _entry(net: Network) -> np.ndarray:
    return 2 * GAMMA / net.throat_radius


def _hub() -> Network:
    """Hub pore 0 with neighbours 1–5 and the inlet 7.  Pores 1–4 lead to the outlets
    8–11; pore 5 leads only to the dead end 6, through the widest throats."""
    coords = [(0, 0), (2, 0), (0, 2), (-2, 0), (0, -2), (1.4, 1.4), (2.8, 2.8), (-1.4, 1.4)]
    coords += [(4, 0), (0, 4), (-4, 0), (0, -4)]
    conns = [(0, 7), (0, 1), (0, 2), (0, 3), (0, 4), (0, 5), (5, 6)]
    conns += [(1, 8), (2, 9), (3, 10), (4, 11)]
    radius = np.array([0.40, 0.30, 0.31, 0.32, 0.33, 0.45, 0.44, 0.35, 0.35, 0.35, 0.35]) * 1e-3
    return _network(np.array(coords) * 1e-3, conns, radius, inlet=7, outlets=range(8, 12))


def test_a_cluster_cut_off_through_the_fifth_neighbour_is_trapped():
    """Invading the hub cuts off {5, 6}, reached through its fifth free neighbour:
    they are trapped and never invaded, as in invasion percolation and the oracle."""
    net = _hub()
    indptr, nbrs, _ = net.adjacency
    assert nbrs[indptr[0] : indptr[1]].tolist() == [1, 2, 3, 4, 5, 7]
    ip = reference_invasion(net, _entry(net))
    assert np.flatnonzero(ip.trapped).tolist() == [5, 6]
    fast = flow.DynamicDrainage(net, **_kw(1e-9))
    slow = ReferenceDrainage(net, **_kw(1e-9))
    events = []
    while not slow.done:
        a, b = fast.step(), slow.step()
        events.append(a.pore)
        assert a.pore == b.pore
        assert np.array_equal(fast.trapped, slow.trapped)
        assert not np.any(fast.invaded & fast.trapped)
    assert fast.done and fast.breakthrough
    assert events == ip.pores_until_breakthrough()[1:].tolist()
    assert np.array_equal(fast.trapped, ip.trapped)


def _delaunay(seed: int, n: int = 160) -> Network:
    """Delaunay triangulation of seeded random points in a 12 mm square: outlets on
    the convex hull, inlet nearest the centre."""
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 2)) * 12e-3
    tri = Delaunay(pts)
    edges = np.vstack([tri.simplices[:, [a, b]] for a, b in ((0, 1), (1, 2), (0, 2))])
    conns = np.unique(np.sort(edges, axis=1), axis=0)
    radius = rng.uniform(0.2e-3, 0.5e-3, conns.shape[0])
    inlet = int(np.argmin(np.hypot(*(pts - 6e-3).T)))
    return _network(pts, conns, radius, inlet=inlet, outlets=np.unique(tri.convex_hull))


def _components(net: Network, pores: np.ndarray) -> np.ndarray:
    """Component label of every pore in the graph of the throats between ``pores``."""
    keep = pores[net.throat_conns].all(axis=1)
    i, j = net.throat_conns[keep].T
    graph = sp.coo_matrix((np.ones(i.size), (i, j)), shape=(net.n_pores,) * 2)
    return connected_components(graph, directed=False)[1]


def _cut_off(net: Network, invaded: np.ndarray) -> np.ndarray:
    """Pores not invaded whose component among the pores not invaded holds no outlet."""
    label = _components(net, ~invaded)
    escapes = np.zeros(label.max() + 1, dtype=bool)
    escapes[label[net.outlets & ~invaded]] = True
    return ~invaded & ~escapes[label]


@pytest.mark.parametrize("seed", [1, 7, 10])
def test_capillary_limit_on_a_delaunay_network_is_invasion_percolation_1e9(seed):
    """Pores of up to ~11 neighbours: at Ca = 1e-7 the dynamic engine invades in IP
    order, traps what IP traps (some through a fifth or later free neighbour), never
    invades a trapped pore, and Q·t equals the invaded volume to 1e-9.  (The balance's
    round-off grows as 1/Ca: ~1e-8 at Ca = 1e-9, on the square lattice too.)"""
    net = _delaunay(seed)
    indptr, nbrs, _ = net.adjacency
    assert np.diff(indptr).max() >= 6
    ip = reference_invasion(net, _entry(net))
    eng = flow.DynamicDrainage(net, **_kw(1e-7))
    v_inlet = net.pore_volume[net.inlet]
    order, worst, late_traps = [], 0.0, 0
    trapped_before_bt = invaded_before_bt = None
    while not eng.done:
        before = eng.invaded | eng.trapped
        trapped_before = eng.trapped.copy()
        ev = eng.step()
        order.append(ev.pore)
        assert not np.any(eng.invaded & eng.trapped)
        invaded = eng.invader_volume.sum() - v_inlet
        worst = max(worst, abs(ev.injected_volume - invaded) / ev.injected_volume)
        # Newly trapped pores outside the clusters of the first four free neighbours.
        free = [q for q in nbrs[indptr[ev.pore] : indptr[ev.pore + 1]] if not before[q]]
        new = eng.trapped & ~trapped_before
        label = _components(net, new)
        late_traps += bool(np.any(new & ~np.isin(label, label[free[:4]])))
        if not ev.breakthrough:
            trapped_before_bt = eng.trapped.copy()
            invaded_before_bt = eng.invaded.copy()
    assert eng.breakthrough
    assert order == ip.pores_until_breakthrough()[1:].tolist()
    expected = _cut_off(net, invaded_before_bt)
    assert np.array_equal(trapped_before_bt, expected)
    assert np.all(ip.trapped[expected])
    assert worst <= 1e-9
    assert late_traps > 0  # else a search of four neighbours would pass too
