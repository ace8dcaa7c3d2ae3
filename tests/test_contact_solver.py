"""The contact backend's solver paths (MODEL.md §11): the reused-factor Newton against
exact Newton, the relaxation where Newton stalls, and the coupling loop's reading of
an unconverged solve.  Tolerances stated in each test."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import inlet_load, relaxed, scene

import hmpnm
from hmpnm.backends import get
from hmpnm.backends.base import Backend, SolveInfo
from hmpnm.backends.contact_law import contact_state, generalized_forces
from hmpnm.case import paper
from hmpnm.errors import BackendError, MechanicsDidNotConverge
from hmpnm.physics.contact import mindlin_shear_modulus
from hmpnm.testing import CONTACT_EXACT_NEWTON, CONTACT_PREVIOUS, CONTACT_SUPERLU

# S48's grains (E* = 1 GPa, σ = 250 Pa): the fluid pushes the inlet grains off their
# contacts with forces of several F0, and Newton alone stalls there.
S48_GRAINS = {"grains.effective_modulus_Pa": 1e9, "grains.confining_stress_Pa": 250.0}


def _path(options, net, spec, fractions):
    with get("contact")(**options) as be:
        be.build(spec)
        xs = []
        for f in fractions:
            be.apply_forces(inlet_load(net, spec, f))
            info = be.solve()
            assert info.converged and not info.unstable
            xs.append(be.positions())
    return np.array(xs)


def test_reused_factor_newton_follows_exact_newton_within_1e_5_of_max_u():
    """15 load steps (inlet loads 0.02–0.3·F0, n = 12, μ = 0.5): the default solver
    (a factorization of the full tangent reused across solves, single precision) and
    the first-landed one (symmetric part, refreshed every 25 solves) give every
    step's positions within 1e-5 of the largest displacement of exact Newton's
    (a fresh factorization every iteration); both stop at a force residual of 1e-6·F0
    (measured 1.3e-6 of max |u|)."""
    net, spec = scene(12)
    fractions = 0.02 * np.arange(1, 16)
    exact = _path(CONTACT_EXACT_NEWTON, net, spec, fractions)
    u_max = np.hypot(*(exact - spec.positions).transpose(2, 0, 1)).max()
    assert u_max > 0.1 * spec.initial_overlap
    for options in ({}, CONTACT_PREVIOUS, CONTACT_SUPERLU):
        x = _path(options, net, spec, fractions)
        assert np.abs(x - exact).max() <= 1e-5 * u_max, options


@pytest.mark.requires_cholmod
def test_cholmod_ldl_solves_the_tangent_as_superlu_to_1e_12():
    """The factor Newton reuses, CHOLMOD's LDLᵀ (the default where scikit-sparse is
    installed) against SuperLU's of the same symmetric tangent (S17's grains, n = 12,
    under an inlet load of 0.2·F0): the same solution of K x = b to 1e-12 relative,
    and the same positions after the solve to 1e-5 of max |u| (both stop at a force
    residual of 1e-6·F0)."""
    import scipy.sparse.linalg as spla

    from hmpnm.backends._cholmod import LdlFactor

    net, spec = scene(12)
    f = inlet_load(net, spec, 0.2)
    xs = {}
    for name in ("cholmod", "superlu"):
        with get("contact")(factorization=name) as be:
            be.build(spec)
            be.apply_forces(f)
            assert be.solve().converged
            xs[name] = be.positions()
            if name == "cholmod":
                assert isinstance(be._lu, LdlFactor)  # the CHOLMOD path ran
                k, dofs, _ = be._assemble(be._x, be._phi, be._refs(), elastic=True)
                sym = ((k + k.T) * 0.5).tocsc()
                b = np.random.default_rng(0).normal(size=len(dofs))
                be._factor(be._x, be._phi, be._refs())
                assert isinstance(be._lu, LdlFactor)  # and not SuperLU against itself
                x_chol = be._lu.solve(b)
                x_lu = spla.splu(sym).solve(b)
                assert np.abs(x_chol - x_lu).max() <= 1e-12 * np.abs(x_lu).max()
    u_max = np.hypot(*(xs["superlu"] - spec.positions).T).max()
    assert u_max > 0
    assert np.abs(xs["cholmod"] - xs["superlu"]).max() <= 1e-5 * u_max


@pytest.mark.requires_cholmod
def test_cholmod_ldl_declines_indefinite_and_singular_and_keeps_its_factors():
    """SymmetricFactorizer: None for an indefinite and for a singular matrix (SuperLU
    then judges); a factor handed out earlier is unchanged by a later refactorization
    of the same pattern; a new pattern gets a new analysis (solves exact to 1e-12)."""
    import scipy.sparse as sp

    from hmpnm.backends._cholmod import SymmetricFactorizer

    f = SymmetricFactorizer()
    lap = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(6, 6), format="csc")
    assert f.factor((lap - 0.5 * sp.identity(6)).tocsc(), 1e-10) is None  # eigenvalue < 0
    singular = lap.tolil()
    singular[0, 0] = 1.0
    singular[5, 5] = 1.0  # the free-free Laplacian: constant vectors in its null space
    assert f.factor(singular.tocsc(), 1e-10) is None
    b = np.arange(1.0, 7.0)
    first = f.factor(lap, 1e-10)
    x_first = first.solve(b)
    second = f.factor((2.0 * lap).tocsc(), 1e-10)
    assert np.allclose(first.solve(b), x_first, rtol=1e-12, atol=0)
    assert np.allclose(second.solve(b), 0.5 * x_first, rtol=1e-12, atol=0)
    big = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(9, 9), format="csc")
    x_big = f.factor(big, 1e-10).solve(np.ones(9))
    assert np.allclose(big @ x_big, np.ones(9), rtol=1e-12, atol=0)


def test_factorization_not_one_of_two_is_one_line_naming_both():
    _net, spec = scene(6)
    with get("contact")(factorization="lapack") as be:
        with pytest.raises(BackendError) as info:
            be.build(spec)
    msg = str(info.value)
    assert "factorization = 'lapack'" in msg and "'cholmod' | 'superlu'" in msg
    assert "\n" not in msg


def test_cholmod_asked_without_scikit_sparse_is_one_line_naming_the_install(monkeypatch):
    from hmpnm.backends import _cholmod

    monkeypatch.setattr(_cholmod, "available", lambda: False)
    _net, spec = scene(6)
    with get("contact")(factorization="cholmod") as be:
        with pytest.raises(BackendError) as info:
            be.build(spec)
    msg = str(info.value)
    assert "scikit-sparse" in msg and "hmpnm[cholmod]" in msg and "\n" not in msg
    with get("contact")() as be:  # the default falls back to SuperLU
        be.build(spec)
        assert be.factorization == "superlu"


@pytest.mark.requires_cholmod
def test_single_precision_newton_keeps_a_float32_superlu_factor():
    """newton_precision = "single" is honoured whatever the default factorization:
    the factor Newton reuses is single precision (SuperLU's; CHOLMOD's is double)."""
    net, spec = scene(12)
    with get("contact")(newton_precision="single") as be:
        be.build(spec)
        be.apply_forces(inlet_load(net, spec, 0.2))
        assert be.solve().converged
        be._factor(be._x, be._phi, be._refs())
        assert be._lu_dtype == np.float32


def test_summary_names_the_factorization_contact_used():
    from hmpnm.backends import _cholmod

    case = paper("S17").replace(**{"network.n": 8})
    r = hmpnm.run(case, backend="contact")
    expected = "cholmod" if _cholmod.available() else "superlu"
    assert r.summary["solver"]["mechanics_factorization"] == expected
    single = hmpnm.run(case, backend="contact", backend_options={"newton_precision": "single"})
    assert single.summary["solver"]["mechanics_factorization"] == "superlu"


def _force_balance(be, spec, f):
    x, phi = be.positions(), be.rotations() * spec.radius
    ci, cj = be._ci, be._cj
    st = contact_state(
        x, phi, ci, cj, x[cj] - x[ci], phi[ci] + phi[cj], be._s, radius=spec.radius,
        modulus=spec.effective_modulus,
        shear_modulus=mindlin_shear_modulus(spec.effective_modulus, spec.poisson_ratio),
        friction=spec.friction_coefficient, tangent=False,
    )  # fmt: skip
    r = generalized_forces(st, ci, cj, spec.n_particles)
    r[:, :2] += f
    held = spec.fixed[:, 0] & spec.fixed[:, 1]
    free = np.column_stack([~spec.fixed, ~held])
    return float(np.abs(r[free]).max())


def test_relaxation_reaches_force_balance_1e_6_where_newton_stalls():
    """S48's grains at n = 12 under an inlet load of 20·F0: Newton alone (no
    relaxation) finds no equilibrium past a fraction of the load; the pseudo-transient
    relaxation does — every free DOF balanced within the tolerance 1e-6·F0, contacts
    opened (fractured), stable."""
    net, spec = scene(12, **S48_GRAINS)
    f = inlet_load(net, spec, 20.0)
    with get("contact")(relax_steps=0) as be:
        be.build(spec)
        be.apply_forces(f)
        try:
            info = be.solve()
            stalled = not info.converged
        except MechanicsDidNotConverge:
            stalled = True
    assert stalled
    with get("contact")() as be:
        be.build(spec)
        be.apply_forces(f)
        info = be.solve()
        assert info.converged and not info.unstable and info.fractured
        assert info.details["relaxations"] >= 1
        assert _force_balance(be, spec, f) <= 1e-6 * spec.confining_force


@pytest.mark.requires_liggghts
def test_relaxed_state_agrees_with_liggghts_within_3pct_max_u():
    """S48's grains at n = 10 under an inlet load of 5·F0, where the relaxation takes
    over (the whole load at once, as a DEM coupling step applies it), against
    LIGGGHTS: max |u| within 3 % (the issue's bound; measured +1.3 %, and −6 % on
    the incremental Newton path), the same fractured verdict."""
    net, spec = scene(10, **S48_GRAINS)
    r = relaxed(("contact", "liggghts"), spec, inlet_load(net, spec, 5.0))
    assert r["contact"][1].details["relaxations"] >= 1
    uc, ud = r["contact"][0], r["liggghts"][0]
    m_d = np.hypot(*ud.T).max()
    assert abs(np.hypot(*uc.T).max() / m_d - 1) < 0.03
    assert r["contact"][1].fractured == r["liggghts"][1].fractured


class _Unconverged(Backend):
    """A backend whose every solve ends unconverged (and not at a limit point)."""

    name = "unconverged-test"

    def build(self, spec):
        self.spec = spec

    def apply_forces(self, forces):
        pass

    def solve(self):
        return SolveInfo(
            converged=False, iterations=1, residual=1.0, open_contacts=0, fractured=False
        )

    def positions(self):
        return self.spec.positions.copy()


def test_coupling_loop_raises_on_an_unconverged_solve_that_is_no_limit_point():
    """SolveInfo.converged False without ``unstable`` stops the run with
    MechanicsDidNotConverge naming the event (never a silent non-equilibrium state)."""
    from hmpnm import registry

    registry.register("unconverged-test", _Unconverged)
    case = paper("S17").replace(**{"network.n": 8})
    try:
        with pytest.raises(MechanicsDidNotConverge, match="event"):
            hmpnm.run(case, backend="unconverged-test", coupling_every=1, refine_coupling=False)
    finally:
        registry._REGISTERED.pop("unconverged-test", None)


@pytest.mark.requires_cholmod
def test_krylov_whole_tangent_agrees_with_superlu_on_a_random_pack_within_1e_5_max_u():
    """S17 on a random pack (n = 14, coupled every 25 events; contacts slide, so
    Newton takes the whole tangent): GMRES preconditioned by CHOLMOD's LDLᵀ
    (``full_solve = "krylov"``, the default off the lattice) against SuperLU's
    factorizations (``"direct"``): the same events and verdicts, every grain's
    displacement within 1e-5 of max |u| (measured 2e-7: both stop at a force residual
    of 1e-6·F0)."""
    _same_random_pack_run({"full_solve": "direct"}, {"full_solve": "krylov"}, 1e-5)


def _same_random_pack_run(options_a: dict, options_b: dict, rel: float) -> None:
    """S17 on a random pack (n = 14, contact every 25 events) with two sets of backend
    options: the same events and verdicts, every grain's displacement within ``rel``
    of max |u|."""
    case = paper("S17").replace(**{"network.n": 14, "network.pack": "random"})
    s, u = [], []
    for opts in (options_a, options_b):
        r = hmpnm.run(
            case, backend="contact", coupling_every=25, refine_coupling=False,
            backend_options=opts,
        )  # fmt: skip
        s.append(r.summary)
        u.append(np.asarray(r.fields["grain_displacement_m"]))
    for key in ("events", "fractured", "rearranged", "unstable", "valid"):
        assert s[0][key] == s[1][key], key
    m = s[0]["max_displacement_m"]
    assert m > 0
    assert np.abs(u[1] - u[0]).max() <= rel * m


def test_lean_gmres_agrees_with_scipy_gmres_to_1e_10_of_the_solution():
    """hmpnm's GMRES (classical Gram–Schmidt twice, left-preconditioned, SciPy's
    stopping rule) against SciPy's ``gmres`` with the same preconditioner on a
    non-symmetric matrix near an SPD one (a 2-D Laplacian plus a 3 % skew part,
    preconditioned by the LDLᵀ-like exact solve of the Laplacian): the same solution
    to 1e-10 of its size (both stop at a preconditioned residual of 1e-8)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from hmpnm.backends._cholmod import gmres_left
    from hmpnm.testing import scipy_krylov_solve

    m = 30
    lap1 = sp.diags([-1.0, 2.0, -1.0], [-1, 0, 1], shape=(m, m))
    lap = (sp.kron(lap1, sp.identity(m)) + sp.kron(sp.identity(m), lap1)).tocsc()
    rng = np.random.default_rng(3)
    skew = sp.random(m * m, m * m, density=2e-3, random_state=rng)
    a = (lap + 0.03 * (skew - skew.T) + 0.05 * sp.diags(rng.uniform(0, 1, m * m))).tocsr()
    prec = spla.factorized(lap)
    b = rng.standard_normal(m * m)
    x_ref, it_ref = scipy_krylov_solve(a, prec, b)
    x, its, ok = gmres_left(a, prec, b, 1e-8, restart=60, maxiter=4)
    assert ok and its > 3
    assert abs(its - it_ref) <= 1
    assert np.abs(x - x_ref).max() <= 1e-10 * np.abs(x_ref).max()
    assert np.linalg.norm(a @ x - b) <= 1e-6 * np.linalg.norm(b)


@pytest.mark.requires_cholmod
def test_cached_pattern_tangent_equals_the_assembled_one_to_1e_13():
    """Off the lattice the tangent is assembled into a sparsity pattern kept per
    contact list: on a random pack (n = 14) pushed outward from its centre by up to
    0.6·F0 a grain (contacts slide), its whole, elastic, symmetric and shifted
    matrices equal ``_assemble``'s to 1e-13 of their norm (the order duplicates are
    summed in and the compiled law's round-off differ: measured 1e-14), on the same
    DOFs; the compiled tangent equals :func:`contact_state`'s 6×6 blocks to 1e-13 of
    the largest entry."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from hmpnm.backends.contact_law import tangent_kernel

    _, spec = scene(14, **{"network.pack": "random"})
    with get("contact")() as be:
        be.build(spec)
        d = spec.positions - spec.positions.mean(axis=0)
        dist = np.hypot(*d.T)[:, None]
        push = 0.6 * spec.confining_force * d / dist * np.exp(-dist / (4 * spec.radius))
        be.apply_forces(push * ~spec.fixed)
        assert be.solve().converged
        assert np.any(be._status == 2)  # sliding contacts
        x, phi, refs = be._x, be._phi, be._refs()
        pc = be._pairs
        for elastic in (True, False):
            jac = np.empty((len(be._ci), 6, 6))
            tangent_kernel(
                x, phi, be._ci, be._cj, *refs, pc.reach, pc.radius_eq, pc.lever_i,
                pc.lever_j, spec.effective_modulus, be.gstar, be.mu, elastic, jac,
            )  # fmt: skip
            ref = be._state(x, phi, refs, tangent=True, elastic=elastic)["J"]
            assert np.abs(jac - ref).max() <= 1e-13 * np.abs(ref).max()
            k0, d0, _ = be._assemble(x, phi, refs, elastic=elastic)
            k1, d1, _ = be._tangent_fast(x, phi, refs, elastic=elastic)
            assert np.array_equal(d0, d1)
            assert spla.norm(k1 - k0) <= 1e-13 * spla.norm(k0)
            assert spla.norm(be._sym_part(k1) - (k0 + k0.T) / 2) <= 1e-13 * spla.norm(k0)
        k0, d0, _ = be._assemble(x, phi, refs, all_free=True)
        ks0 = k0 + sp.identity(len(d0)) * (0.3 * be._kn0)
        ks1, sym1, d1 = be._shifted_fast(x, phi, refs, 0.3 * be._kn0)
        assert np.array_equal(d0, d1)
        assert spla.norm(ks1 - ks0) <= 1e-13 * spla.norm(ks0)
        assert spla.norm(sym1 - (ks0 + ks0.T) / 2) <= 1e-13 * spla.norm(ks0)


@pytest.mark.requires_cholmod
def test_exact_newton_krylov_agrees_with_the_modified_one_within_1e_5_max_u():
    """S17 on a random pack (n = 14, every 25 events): exact Newton by GMRES with its
    preconditioner kept over solves (the default) against the reused-tangent Newton
    before it (:data:`CONTACT_KRYLOV_MODIFIED`): the same events and verdicts, every
    grain's displacement within 1e-5 of max |u| (measured 1e-9: both stop at a force
    residual of 1e-6·F0)."""
    from hmpnm.testing import CONTACT_KRYLOV_MODIFIED

    _same_random_pack_run(CONTACT_KRYLOV_MODIFIED, {}, 1e-5)


@pytest.mark.requires_cholmod
def test_krylov_preconditioner_verdict_kept_only_where_contacts_closed_or_were_appended():
    """After a solve on a random pack (n = 14) the LDLᵀ's positive-definite verdict
    stands for the state reached; it still stands when a contact it had open is
    closed or a contact between grains it holds is appended (stiffness added), and
    not when a contact it had closed opens or an appended contact reaches a grain
    whose DOFs it lacks."""
    _, spec = scene(14, **{"network.pack": "random"})
    with get("contact")() as be:
        be.build(spec)
        d = spec.positions - spec.positions.mean(axis=0)
        dist = np.hypot(*d.T)[:, None]
        be.apply_forces(0.3 * spec.confining_force * d / dist * ~spec.fixed)
        assert be.solve().converged
        assert be.krylov_verdict_holds()
        status = be._status.copy()
        free_i = be._free.reshape(-1, 3)[be._ci].any(axis=1)
        closed = np.flatnonzero((status != 0) & free_i)  # grain i free
        opened = status.copy()
        opened[closed[0]] = 0
        assert not be._kprec_matches(opened)
        assert np.any(status == 0)
        shut = status.copy()
        shut[np.flatnonzero(status == 0)[0]] = 1
        assert be._kprec_matches(shut)
        ci0, cj0 = be._ci, be._cj
        i, j = int(ci0[closed[0]]), int(cj0[closed[0]])
        be._ci, be._cj = np.r_[ci0, i], np.r_[cj0, j]  # a second contact, same grains
        assert be._kprec_matches(np.r_[status, 1])
        dofs = be._kprec_dofs
        be._kprec_dofs = dofs[dofs // 3 != i]  # as if grain i had no stiffness in it
        assert not be._kprec_matches(np.r_[status, 1])
        be._kprec_dofs = dofs
        be._ci, be._cj = ci0, cj0
