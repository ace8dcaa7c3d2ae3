"""Flow engine: the laws it rests on (MODEL.md §3–4, §9). Tolerances in the names/asserts."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from hmpnm import flow, network
from hmpnm.physics import conductance
from hmpnm.testing import ReferenceDrainage

GAMMA = 0.045


def _engine(net, mu_in, mu_def, rate, **kw):
    return flow.DynamicDrainage(
        net,
        interfacial_tension=GAMMA,
        invading_viscosity=mu_in,
        defending_viscosity=mu_def,
        rate=rate,
        **kw,
    )


def _rate_for_ca(ca, mu_in, a=1e-3):
    return ca * GAMMA / mu_in * math.pi * a * a


# -- single phase -------------------------------------------------------------------
def test_poiseuille_single_throat():
    """q = π r⁴ Δp / (8 μ L) on each throat, to 1e-12 relative."""
    r, length, mu, dp = 4e-4, 2e-3, 1e-3, 10.0
    assert float(conductance(r, length, mu)) * dp == pytest.approx(
        math.pi * r**4 * dp / (8 * mu * length), rel=1e-12
    )
    # n = 2 quarter lattice: the inlet reaches two outlets through two half throats.
    net = network.lattice(2, throat_radius=np.array([3e-4, 4e-4, 5e-4, 6e-4]))
    sol = flow.single_phase(net, viscosity=mu, inlet_pressure=dp)
    into = [t for t in range(net.n_throats) if net.inlet in net.throat_conns[t]]
    assert len(into) == 2
    for t in into:
        rt = net.throat_radius[t]
        g = 0.5 * math.pi * rt**4 / (8 * mu * net.throat_length[t])
        assert abs(sol.throat_flow[t]) == pytest.approx(g * dp, rel=1e-12)


def test_kirchhoff_interior_net_flow_zero_1e10():
    """Net flow into every interior pore is 0 to 1e-10 of Q; the outlets take all of Q."""
    net = network.lattice(30, seed=3)
    q = 1e-7
    sol = flow.single_phase(net, viscosity=1e-3, rate=q)
    net_in = np.zeros(net.n_pores)
    i, j = net.throat_conns.T
    np.add.at(net_in, i, -sol.throat_flow)
    np.add.at(net_in, j, sol.throat_flow)
    interior = ~net.outlets
    interior[net.inlet] = False
    assert np.abs(net_in[interior]).max() <= 1e-10 * q
    assert net_in[net.inlet] == pytest.approx(-q, rel=1e-10)
    assert net_in[net.outlets].sum() == pytest.approx(q, rel=1e-10)


def test_uniform_network_pressure_has_lattice_symmetry_1e12():
    """λ = 0: the quarter field is symmetric about the diagonal; the full field
    under the square's 8 symmetries (1e-12 relative)."""
    nq = network.lattice(15, disorder=0.0)
    p = flow.single_phase(nq, viscosity=1e-3, rate=1e-8).pressure.reshape(15, 15)
    assert np.allclose(p, p.T, rtol=1e-12, atol=0)
    nf = network.lattice(15, disorder=0.0, domain="full")
    pf = flow.single_phase(nf, viscosity=1e-3, rate=1e-8).pressure.reshape(15, 15)
    scale = np.abs(pf).max()
    for img in (pf.T, pf[::-1, :], pf[:, ::-1], np.rot90(pf), np.rot90(pf, 2)):
        assert np.abs(img - pf).max() <= 1e-12 * scale


def test_quarter_equals_full_quadrant_lambda0_1e12():
    """λ = 0: the quarter domain at Q is the full domain at 4Q, one quadrant (1e-12)."""
    m = 12
    nq = network.lattice(m, disorder=0.0)
    nf = network.lattice(2 * m - 1, disorder=0.0, domain="full")
    q = 1e-8
    pq = flow.single_phase(nq, viscosity=1e-3, rate=q).pressure.reshape(m, m)
    pf = flow.single_phase(nf, viscosity=1e-3, rate=4 * q).pressure.reshape(2 * m - 1, 2 * m - 1)
    # Quarter (i, j) with inlet at (m-1, m-1) ↔ full (c - (m-1-i), c - (m-1-j)), c = m - 1.
    quadrant = pf[:m, :m]
    assert np.abs(quadrant - pq).max() <= 1e-12 * np.abs(pq).max()


def test_permeability_of_uniform_lattice_is_analytic_1e10():
    """k = π r⁴ / (16 a d) for equal throats of radius r (linear flow across the lattice)."""
    a, r = 1e-3, 5e-4
    net = network.lattice(20, grain_radius=a, disorder=0.0, spacing=1.9e-3)
    k = flow.permeability(net)
    assert k == pytest.approx(math.pi * r**4 / (16 * a * 1.9e-3), rel=1e-10)


# -- invasion percolation --------------------------------------------------------------
def _ip_slow(net, entry):
    """The obvious heap IP (oracle): pore order from the inlet, ties by throat index."""
    nbr = [[] for _ in range(net.n_pores)]
    for t, (i, j) in enumerate(net.throat_conns):
        nbr[i].append((t, j))
        nbr[j].append((t, i))
    invaded = {net.inlet}
    order = [net.inlet]
    heap = [(entry[t], t, q) for t, q in nbr[net.inlet]]
    heapq.heapify(heap)
    while heap:
        _, t, q = heapq.heappop(heap)
        if q in invaded:
            continue
        invaded.add(q)
        order.append(q)
        for t2, q2 in nbr[q]:
            if q2 not in invaded:
                heapq.heappush(heap, (entry[t2], t2, q2))
    return order


def _trapped_slow(net, order):
    """Trapped pores by brute force: before each step, is the pore's defending
    cluster connected to an outlet?  (scipy connected components; outlet pores
    stay escape routes once invaded, as in OpenPNM)"""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    i, j = net.throat_conns.T
    defended = np.ones(net.n_pores, dtype=bool)
    defended[net.inlet] = False
    trapped = np.zeros(net.n_pores, dtype=bool)
    for p in order[1:]:
        keep = defended[i] & defended[j]
        g = sp.coo_matrix((np.ones(keep.sum()), (i[keep], j[keep])), shape=(net.n_pores,) * 2)
        _, lab = connected_components(g, directed=False)
        ok_labels = set(lab[net.outlets])
        if lab[p] not in ok_labels and not net.outlets[p]:
            trapped[p] = True
        if not net.outlets[p]:
            defended[p] = False
    return trapped


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_invasion_percolation_matches_slow_oracle(seed):
    net = network.lattice(14, seed=seed)
    entry = 2 * GAMMA / net.throat_radius
    res = flow.invasion_percolation(net, GAMMA, trapping=False)
    assert res.order.tolist() == _ip_slow(net, entry)
    full = _ip_slow(net, entry)
    trapped = flow.invasion_percolation(net, GAMMA).trapped
    assert np.array_equal(trapped, _trapped_slow(net, full))


def test_invasion_percolation_entry_pressures_are_the_invaded_throats():
    net = network.lattice(12, seed=4)
    res = flow.invasion_percolation(net, GAMMA, trapping=False)
    entry = 2 * GAMMA / net.throat_radius
    # Step k's pressure is the smallest entry pressure on the cluster boundary then.
    inv = np.zeros(net.n_pores, dtype=bool)
    inv[net.inlet] = True
    for k in range(1, 30):
        i, j = net.throat_conns.T
        boundary = inv[i] ^ inv[j]
        assert res.entry_pressure[k] == pytest.approx(entry[boundary].min(), rel=1e-15)
        inv[res.order[k]] = True


def test_degenerate_ties_are_deterministic():
    """λ = 0 (all entry pressures equal): ties go to the lower throat index, every run."""
    net = network.lattice(8, disorder=0.0)
    a = flow.invasion_percolation(net, GAMMA)
    b = flow.invasion_percolation(net, GAMMA)
    assert a.order.tolist() == b.order.tolist()
    assert a.order.tolist() == _ip_slow(net, 2 * GAMMA / net.throat_radius)[: a.order.size]


# -- dynamic engine -------------------------------------------------------------------
@pytest.mark.parametrize(
    ("mu_in", "ca"), [(0.028, 1e-2), (1e-5, 1e-2), (0.028, 1e-6)], ids=["M28", "M001", "lowCa"]
)
def test_volume_conserved_1e9(mu_in, ca):
    """Injected Q·t equals the invaded volume (less the inlet pore) after every event."""
    net = network.lattice(20, seed=5)
    q = _rate_for_ca(ca, mu_in)
    eng = _engine(net, mu_in, 1e-3, q)
    v_inlet = net.pore_volume[net.inlet]
    worst = 0.0
    while not eng.done:
        ev = eng.step()
        invaded = eng.invader_volume.sum() - v_inlet
        worst = max(worst, abs(ev.injected_volume - invaded) / ev.injected_volume)
    assert eng.breakthrough
    assert worst <= 1e-9


@pytest.mark.parametrize("seed", range(5))
def test_capillary_limit_same_order_as_invasion_percolation(seed):
    """Ca ≤ 1e-8: the dynamic engine invades in IP order; trapped pores are never invaded."""
    net = network.lattice(20, seed=seed)
    mu = 1e-3
    eng = _engine(net, mu, mu, _rate_for_ca(1e-9, mu))
    events = eng.run()
    ip = flow.invasion_percolation(net, GAMMA)
    dyn_order = [e.pore for e in events]
    assert dyn_order == ip.pores_until_breakthrough()[1:].tolist()
    assert not np.any(eng.invaded & eng.trapped)
    assert np.all(ip.pore_step[eng.trapped] == -1)
    assert eng.trapped.sum() > 0  # the test would be empty without trapping


@pytest.mark.parametrize("max_rank", [8, 96])
def test_compiled_engine_equals_reference_oracle_1e10(max_rank):
    """The compiled Woodbury engine gives the events of the slow reference, which
    refactorizes for every solve (and of its Python low-rank variant)."""
    net = network.lattice(16, seed=7)
    q = _rate_for_ca(1e-2, 0.028)
    fast = _engine(net, 0.028, 1e-3, q, max_rank=max_rank).run()
    kw = dict(interfacial_tension=GAMMA, invading_viscosity=0.028, defending_viscosity=1e-3, rate=q)
    slow = ReferenceDrainage(net, solver="direct", **kw).run()
    mid = ReferenceDrainage(net, solver="lowrank", max_rank=16, **kw).run()
    for other in (slow, mid):
        assert [e.pore for e in fast] == [e.pore for e in other]
        t_fast = np.array([e.time for e in fast])
        t_other = np.array([e.time for e in other])
        assert np.abs(t_fast - t_other).max() <= 1e-10 * t_other.max()
        p_fast = np.array([e.inlet_pressure for e in fast])
        p_other = np.array([e.inlet_pressure for e in other])
        assert np.abs(p_fast - p_other).max() <= 1e-10 * np.abs(p_other).max()


def test_compiled_engine_pressure_field_equals_reference_1e10():
    """Event by event, the full pressure field and the trapped set match the oracle."""
    net = network.lattice(14, seed=9)
    q = _rate_for_ca(1e-4, 1e-3)
    kw = dict(interfacial_tension=GAMMA, invading_viscosity=1e-3, defending_viscosity=1e-3, rate=q)
    fast = flow.DynamicDrainage(net, max_rank=12, **kw)
    slow = ReferenceDrainage(net, solver="direct", **kw)
    while not slow.done:
        a, b = fast.step(), slow.step()
        assert a.pore == b.pore
        scale = np.abs(slow.pressure).max()
        assert np.abs(fast.pressure - slow.pressure).max() <= 1e-10 * scale
        assert np.array_equal(fast.trapped, slow.trapped)
    assert fast.done
    assert slow.trapped.sum() > 0


def _mean_saturation(mu_in, mu_def, ca, seeds=range(3), n=24):
    sats = []
    for s in seeds:
        eng = _engine(network.lattice(n, seed=s), mu_in, mu_def, _rate_for_ca(ca, mu_in))
        sats.append(eng.run()[-1].saturation)
    return float(np.mean(sats))


def test_viscous_limit_stable_front_m100_raises_saturation():
    """M = 100: breakthrough saturation at Ca = 0.1 exceeds that at Ca = 1e-7 by > 0.15."""
    low = _mean_saturation(0.1, 1e-3, 1e-7)
    high = _mean_saturation(0.1, 1e-3, 1e-1)
    assert high > low + 0.15


def test_viscous_fingering_m001_lowers_saturation():
    """M = 0.01: breakthrough saturation at Ca = 0.1 is below that at Ca = 1e-7 by > 0.1."""
    low = _mean_saturation(1e-5, 1e-3, 1e-7)
    high = _mean_saturation(1e-5, 1e-3, 1e-1)
    assert high < low - 0.1


def test_pressures_are_finite_and_events_ordered():
    net = network.lattice(12, seed=2)
    eng = _engine(net, 0.028, 1e-3, _rate_for_ca(1e-3, 0.028))
    events = eng.run()
    times = np.array([e.time for e in events])
    assert np.all(np.diff(times) >= 0)
    assert np.all(np.isfinite(eng.pressure))
    with pytest.raises(StopIteration):
        eng.step()


# -- OpenPNM ----------------------------------------------------------------------------
@pytest.mark.requires_openpnm
def test_invasion_order_equals_openpnm():
    """Our IP with trapping gives OpenPNM 3.6's pore order and trapped set on the same radii."""
    op = pytest.importorskip("openpnm")
    from hmpnm.studies.openpnm import openpnm_invasion

    net = network.lattice(30, seed=11)
    ours = flow.invasion_percolation(net, GAMMA)
    seq, trapped = openpnm_invasion(op, net, 2 * GAMMA / net.throat_radius)
    theirs = np.argsort(seq, kind="stable")
    theirs = theirs[~trapped[theirs]]
    assert trapped.sum() > 20
    assert np.array_equal(trapped, ours.trapped)
    assert theirs.tolist() == ours.order.tolist()


def test_core_small_solve_and_path_merge_match_numpy():
    """The compiled core's pivoted solve and elimination-tree path merge (which
    replace np.linalg.solve and np.unique there) against numpy."""
    from hmpnm.flow import _woodbury as core

    rng = np.random.default_rng(3)
    for k in (1, 2, 5, 17):
        a = np.eye(k) + rng.normal(size=(k, k))
        if k > 1:
            a[0, 0] = 0.0  # needs a row exchange
        b = rng.normal(size=k)
        want = np.linalg.solve(a, b)
        got = core._dense_solve(a.copy(), b.copy())
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    for _ in range(50):
        pa = np.unique(rng.integers(0, 40, size=rng.integers(1, 8)))
        pb = np.unique(rng.integers(0, 40, size=rng.integers(0, 8)))
        path = np.r_[pa, pb].astype(np.int64)
        np.testing.assert_array_equal(core._merge_paths(path, path.size), np.unique(path))


def test_core_structs_share_the_arrays_they_write():
    """The kernels' structs hold the engine's own arrays (their writes are seen), and
    an array the kernels write that would have to be copied is refused."""
    from hmpnm.flow import _layout as core

    net = network.lattice(6, seed=0)
    eng = _engine(net, 1e-3, 1e-3, 1e-7)
    eng.step()
    assert eng.invaded.sum() == 2  # the kernel's write reached the named tuple's array
    bad = eng._st._replace(vol_in=eng._st.vol_in.astype(np.float32))
    with pytest.raises(ValueError, match="vol_in"):
        core.struct(bad)


def test_core_named_slots_write_the_kernels_slots():
    """Each name of Meta / Scalars reads and writes the one slot the kernels use."""
    from hmpnm.flow import _layout as lay

    names = [
        (lay.Meta, "slots", lay.M_SLOTS), (lay.Meta, "static_ok", lay.M_STATIC_OK),
        (lay.Meta, "factorizations", lay.M_FACTORS), (lay.Meta, "columns", lay.M_COLUMNS),
        (lay.Meta, "n_cand", lay.M_NCAND), (lay.Meta, "iterations", lay.M_ITERS),
        (lay.Meta, "inlet", lay.M_INLET), (lay.Meta, "max_iterations", lay.M_MAXIT),
        (lay.Meta, "events", lay.M_EVENTS), (lay.Meta, "left_looking", lay.M_LEFT),
        (lay.Scalars, "rate", lay.F_RATE), (lay.Scalars, "stabilizer", lay.F_STAB),
        (lay.Scalars, "time", lay.F_TIME),
    ]  # fmt: skip
    for cls, name, index in names:
        view = cls()
        setattr(view, name, 7)
        assert np.flatnonzero(view.array).tolist() == [index], name
        view.array[index] = 3
        assert getattr(view, name) == 3, name


def test_radii_changed_after_breakthrough_are_taken_without_a_factorization():
    # No interval is solved after breakthrough, so nothing is factorized: the last
    # event's state can leave the matrix singular (a random pack, S13 on contact at
    # n = 20, pack seed 1, failed with "pressure matrix is not positive definite"
    # when the last coupling step updated the radii after breakthrough).
    from hmpnm.physics import entry_pressure

    net = network.lattice(8, seed=2)
    eng = _engine(net, 1e-2, 1e-3, _rate_for_ca(1e-4, 1e-2))
    eng.run()
    assert eng.done
    before = eng.factorizations
    r = 0.9 * net.throat_radius
    eng.update_radii(r)
    assert eng.factorizations == before
    np.testing.assert_array_equal(eng.radius, r)
    np.testing.assert_array_equal(eng.entry, entry_pressure(r, GAMMA, 0.0))
