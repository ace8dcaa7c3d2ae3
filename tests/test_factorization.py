"""The supernodal Cholesky of the flow engine against the left-looking one (the
oracle) and against the matrix itself; the coupled run it drives against the same
run on the oracle.  Tolerances in the names/asserts."""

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
