"""Fast paths of the flow engine against their oracles: the supernodal Cholesky
against the left-looking one and the matrix itself, the deferred front rows
against the immediate ones, the local trapping shortcut against the plain rule,
and the coupled run against the same run on the oracle and on the tree before
(tests/golden).  Tolerances in the names/asserts."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hmpnm import network
from hmpnm.flow._cholesky import LaplacianCholesky, _numeric_left
from hmpnm.flow._supernodal import numeric_super, supernodes


def _lower(chol, g, ground):
    """The lower triangle (permuted, CSC values) of the Laplacian of g + ground."""
    n = chol.n
    i, j = chol.conns[:, 0], chol.conns[:, 1]
    diag = np.zeros(n)
    np.add.at(diag, i[~chol.dirichlet[i]], g[~chol.dirichlet[i]])
    np.add.at(diag, j[~chol.dirichlet[j]], g[~chol.dirichlet[j]])
    diag += ground
    diag[chol.dirichlet] = 1.0
    lo_x = np.empty(chol._lo_i.size)
    lo_x[chol._lo_off_slot] = -g[chol._inner]
    lo_x[chol._lo_diag_slot] = diag[chol.perm]
    return lo_x


def _factor_both(net, g, ground):
    chol = LaplacianCholesky(
        np.ascontiguousarray(net.throat_conns), net.n_pores, net.outlets, net.pressure_order
    )
    sn = supernodes(chol._lp, chol._li, chol._parent)
    lo_x = _lower(chol, g, ground)
    n = chol.n
    left, sup = np.zeros(chol.nnz), np.full(chol.nnz, np.nan)
    ok_left = _numeric_left(
        chol._lo_p, chol._lo_i, lo_x, chol._lp, chol._li, chol._rp, chol._rk, chol._rpos, n,
        left, np.zeros(n),
    )  # fmt: skip
    ok_sup = numeric_super(
        chol._lo_p, chol._lo_i, lo_x, chol._lp, chol._li, sn.sn_ptr, sn.up_ptr, sn.up_k,
        sn.up_a, sn.up_b, sup, np.zeros(n, dtype=np.int64), np.zeros(sn.tmp_size),
    )  # fmt: skip
    return chol, lo_x, ok_left, left, ok_sup, sup, sn


@pytest.mark.parametrize("n", [12, 40])
def test_supernodal_factor_equals_left_looking_and_reproduces_matrix_1e12(n):
    net = network.lattice(n, seed=3)
    rng = np.random.default_rng(n)
    g = rng.uniform(0.05, 2.0, net.n_throats)
    g[rng.random(net.n_throats) < 0.1] = 0.0  # shut throats are stored zeros
    ground = np.zeros(net.n_pores)
    ground[net.inlet] = 0.3
    chol, lo_x, ok_left, left, ok_sup, sup, sn = _factor_both(net, g, ground)
    assert ok_left and ok_sup
    assert np.diff(sn.sn_ptr).max() > 1  # the test exercises multi-column supernodes
    assert np.max(np.abs(sup - left)) <= 1e-12 * np.max(np.abs(left))
    # L Lᵀ equals the (permuted) matrix, built independently from the lower triangle.
    cols = np.repeat(np.arange(chol.n), np.diff(chol._lp))
    lmat = sp.csc_matrix((sup, (chol._li, cols)), shape=(chol.n, chol.n))
    lo_cols = np.repeat(np.arange(chol.n), np.diff(chol._lo_p))
    a_lo = sp.csc_matrix((lo_x, (chol._lo_i, lo_cols)), shape=(chol.n, chol.n))
    a = (a_lo + sp.triu(a_lo.T, 1)).toarray()
    assert np.max(np.abs((lmat @ lmat.T).toarray() - a)) <= 1e-12 * np.max(np.abs(a))


def test_supernodal_factor_reports_a_matrix_that_is_not_positive_definite():
    net = network.lattice(12, seed=0)
    g = np.ones(net.n_throats)
    inner = ~net.outlets[net.throat_conns].any(axis=1)
    g[np.flatnonzero(inner)[0]] = -50.0  # a negative conductance: indefinite
    ground = np.zeros(net.n_pores)
    ground[net.inlet] = 1.0
    *_, ok_left, _, ok_sup, _, _ = _factor_both(net, g, ground)
    assert not ok_left and not ok_sup


def test_coupled_spring_run_supernodal_equals_left_looking_1e9(monkeypatch):
    """S17 (spring, every event): max |u|, saturation, P_max within 1e-9 relative and
    the same invasion order as the run on the left-looking factorization."""
    import hmpnm
    from hmpnm.case import paper
    from hmpnm.flow import DynamicDrainage
    from hmpnm.jobs import run as jobs_run

    def engine(kind):
        def make(case, net, conductance_tol=0.0):
            inputs = jobs_run.drainage_inputs(case)
            return DynamicDrainage(
                net, **inputs, conductance_tol=conductance_tol, factorization=kind
            )

        return make

    case = paper("S17").replace(**{"network.n": 24})
    out = {}
    for kind in ("left-looking", "supernodal"):
        monkeypatch.setattr(jobs_run, "make_engine", engine(kind))
        out[kind] = hmpnm.run(case)
    a, b = out["left-looking"], out["supernodal"]
    assert a.summary["events"] == b.summary["events"] > 100
    assert a.summary["max_displacement_m"] > 0
    for key in ("max_displacement_m", "saturation_at_breakthrough", "P_max_Pa"):
        assert b.summary[key] == pytest.approx(a.summary[key], rel=1e-9, abs=0), key
    assert np.array_equal(a.outcome.invasion_event, b.outcome.invasion_event)


def _bfs_trapped(net, invasion_event):
    """Trapped pores from the invasion order by the plain rule (MODEL.md §3): after
    each event, a cluster of neighbours of the filled pore with no path through
    pores neither invaded nor trapped to an outlet is trapped."""
    from collections import deque

    indptr, nbrs, _ = net.adjacency
    order = np.argsort(np.where(invasion_event >= 0, invasion_event, np.iinfo(np.int64).max))
    invaded = np.zeros(net.n_pores, dtype=bool)
    invaded[net.inlet] = True
    trapped = np.zeros(net.n_pores, dtype=bool)
    for p in order[: int((invasion_event >= 0).sum())]:
        invaded[p] = True
        for q0 in nbrs[indptr[p] : indptr[p + 1]]:
            if invaded[q0] or trapped[q0]:
                continue
            seen, todo, reached = {q0}, deque([q0]), bool(net.outlets[q0])
            while todo and not reached:
                x = todo.popleft()
                for q in nbrs[indptr[x] : indptr[x + 1]]:
                    if not (invaded[q] or trapped[q] or q in seen):
                        seen.add(q)
                        todo.append(q)
                        reached |= bool(net.outlets[q])
            if not reached:
                trapped[list(seen)] = True
    return trapped


@pytest.mark.parametrize("seed", [0, 1])
def test_trapped_set_equals_plain_breadth_first_rule(seed):
    """The engine's trapping (with its local shortcut) marks exactly the pores the
    plain rule marks, on rigid S17 networks where clusters do get trapped."""
    import hmpnm
    from hmpnm.case import paper

    case = paper("S17").replace(**{"network.n": 30, "network.seed": seed, "run.backend": "rigid"})
    res = hmpnm.run(case)
    net = network.from_case(case)
    expected = _bfs_trapped(net, np.asarray(res.outcome.invasion_event))
    assert expected.sum() > 0
    assert res.summary["trapped_pores"] == int(expected.sum())
    assert np.array_equal(res.outcome.final.status == 3, expected)  # 3: trapped


def test_engine_conductances_equal_physics_conductance_bitwise():
    """The engine takes π r⁴ once per radius update; its conductances are still
    physics.conductance's, bit for bit."""
    from hmpnm.flow import DynamicDrainage
    from hmpnm.physics import conductance

    net = network.lattice(10, seed=2)
    eng = DynamicDrainage(
        net, interfacial_tension=0.045, invading_viscosity=0.028, defending_viscosity=1e-3,
        rate=1e-6,
    )  # fmt: skip
    r = net.throat_radius * (1.0 + 0.01 * np.sin(np.arange(net.n_throats)))
    eng.update_radii(r)
    share = net.throat_share
    assert np.array_equal(eng._g_in, share * conductance(r, net.throat_length, 0.028))
    assert np.array_equal(eng._g_def, share * conductance(r, net.throat_length, 1e-3))
    assert np.array_equal(eng._g_unit, conductance(r, net.throat_length, 1.0))


def test_coupled_spring_run_equals_tree_before_1e9():
    """S17 at n = 24 (spring, every event) as the main tree before these fast paths
    ran it (numbers from a child process of that tree, tests/golden; that tree had
    fixed pore volumes): max |u|, saturation and P_max within 1e-9 relative, the
    same invasion order."""
    import json
    from pathlib import Path

    import hmpnm
    from hmpnm.case import paper

    gold = json.loads((Path(__file__).parent / "golden" / "coupled_S17_n24_main.json").read_text())
    res = hmpnm.run(
        paper("S17").replace(**{"network.n": 24, "run.pore_volumes": "fixed"}), backend="spring"
    )
    assert res.summary["events"] == gold["events"]
    for key in ("max_displacement_m", "saturation_at_breakthrough", "P_max_Pa"):
        assert res.summary[key] == pytest.approx(gold[key], rel=1e-9, abs=0), key
    assert np.array_equal(res.outcome.invasion_event, gold["invasion_event"])


def test_deferred_front_rows_give_the_same_events_1e10():
    """Stepping with the pressure field (new front pores get their rows of W at the
    next flush) against stepping without it (rows at once): the same pores in the
    same order, times and inlet pressures within 1e-10 relative."""
    from hmpnm.flow import DynamicDrainage

    net = network.lattice(24, seed=5)
    kw = dict(interfacial_tension=0.045, invading_viscosity=0.028, defending_viscosity=1e-3)
    runs = []
    for want in (True, False):
        eng = DynamicDrainage(net, rate=1e-6, **kw)
        events = []
        while not eng.done:
            events.append(eng.step(want_pressure=want))
        runs.append(events)
    a, b = runs
    assert len(a) == len(b) > 100
    assert [e.pore for e in a] == [e.pore for e in b]
    assert any(e.newly_trapped for e in a)
    for ea, eb in zip(a, b, strict=True):
        assert ea.time == pytest.approx(eb.time, rel=1e-10, abs=0)
        assert ea.inlet_pressure == pytest.approx(eb.inlet_pressure, rel=1e-10, abs=0)


def test_supernodal_factor_of_a_diagonal_matrix_is_its_square_root():
    """No throat between two held pores: L is the diagonal's square root."""
    lp = np.arange(5, dtype=np.int64)
    li = np.arange(4, dtype=np.int64)
    sn = supernodes(lp, li, -np.ones(4, dtype=np.int64))
    assert sn.up_k.size == 0
    d = np.array([4.0, 9.0, 2.0, 1.0])
    lx = np.zeros(4)
    ok = numeric_super(
        lp, li, d, lp, li, sn.sn_ptr, sn.up_ptr, sn.up_k, sn.up_a, sn.up_b, lx,
        np.zeros(4, dtype=np.int64), np.zeros(sn.tmp_size),
    )  # fmt: skip
    assert ok
    assert np.array_equal(lx, np.sqrt(d))
