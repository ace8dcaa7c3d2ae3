"""The contact backend's linear algebra (MODEL.md §11): the free DOFs' tangent, its
factorization for Newton with the stability verdict, the pseudo-transient
relaxation that takes over where Newton stalls.  A mixin of
:class:`~hmpnm.backends.contact.ContactBackend` (it uses that class's state)."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import BackendError, MechanicsDidNotConverge
from . import _cholmod
from ._cholmod import KrylovSolve, LdlFactor
from ._superlu import splu
from .contact_krylov import KRYLOV_REFRESH_ITERATIONS
from .contact_law import SLIDE, Attempt, Tangent, Trial, eigenvalues_near_zero, slide_set
from .contact_list import ContactList

# the relaxation's pseudo-time steps by GMRES to this: a step of a path, not an answer
# (the equilibrium it leads to is Newton's, to the force tolerance)
RELAX_RTOL = 1e-4
# a step mark with grains that went less than this (radii of the smallest grain) since
# the last mark and no fall of the unbalanced force: the relaxation has stalled
RELAX_MOVING = 0.1


class ContactSolver(ContactList):
    """Tangent assembly, factorization, relaxation and contact list of
    :class:`ContactBackend`."""

    def solver_settings(self) -> dict[str, Any]:
        """The factorization Newton used (it changes results at tolerance level)."""
        return {"mechanics_factorization": self._effective_factorization(self.options)}

    @classmethod
    def resolved_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """``options`` with the factorization this install uses for them filled in."""
        return {**options, "factorization": cls._effective_factorization(options)}

    @staticmethod
    def _effective_factorization(options: dict[str, Any]) -> str:
        """CHOLMOD where asked for or the default here, except for the paths that
        keep SuperLU (single precision, the full tangent)."""
        fac = str(options.get("factorization", _cholmod.default_factorization()))
        keeps_superlu = options.get("newton_precision", "double") == "single" or (
            options.get("newton_tangent", "sym") == "full"
        )
        return "superlu" if keeps_superlu else fac

    def _setup_krylov(self, spec) -> None:
        """The ``full_solve`` option and GMRES's state.  The square lattice keeps
        SuperLU's path by default: its results are pinned bit for bit to the landed
        backend's, and GMRES's steps (equal to tolerance) make its path-sensitive
        cases (S48) take other sub-steps."""
        self.full_solve = str(
            self.options.get("full_solve", "direct" if spec.is_lattice else "krylov")
        )
        if self.full_solve not in ("krylov", "direct"):
            raise BackendError(
                f"contact: full_solve = {self.full_solve!r}: allowed 'krylov' | 'direct'"
            )
        self._krylov = (
            self.full_solve == "krylov"
            and self.factorization == "cholmod"
            and self.tangent == "sym"
            and self.precision == "double"
        )
        if self._krylov:
            self._cholmod_shifted = _cholmod.SymmetricFactorizer()  # the relaxation's
        self._verdict_stale = False  # the last factor's verdict is an older one's
        self._prec = None  # GMRES's preconditioner (an LDLᵀ), its DOFs, status, uses
        self._prec_dofs: np.ndarray | None = None
        self._prec_status: np.ndarray | None = None
        self._prec_walls: np.ndarray | None = None  # what the walls touched at it
        self._lu_walls: np.ndarray | None = None  # … and at Newton's factor
        self._prec_uses = 0
        self.krylov_newton = str(self.options.get("krylov_newton", "exact"))
        if self.krylov_newton not in ("exact", "modified"):
            raise BackendError(
                f"contact: krylov_newton = {self.krylov_newton!r}: allowed 'exact' | 'modified'"
            )
        if self._krylov:
            self._krylov_setup()

    def _step(self, x, phi, r, dq, refs, load):
        """(x, phi) + dq and the state there; on the whole tangent by GMRES (sliding
        contacts) a step that raises the unbalanced force (2-norm) is cut back,
        halved up to six times.  Returns the :class:`~.contact_law.Trial`."""
        x_try, phi_try = x + dq[:, 0:2], phi + dq[:, 2]
        r_try, status, s_new, hmax = self._eval(x_try, phi_try, refs, load)
        if isinstance(self._lu, KrylovSolve):
            free = self._free
            norm0 = float(np.linalg.norm(r[free]))
            for _ in range(6):
                if not float(np.linalg.norm(r_try[free])) > norm0:
                    break
                dq = dq * 0.5
                x_try, phi_try = x + dq[:, 0:2], phi + dq[:, 2]
                r_try, status, s_new, hmax = self._eval(x_try, phi_try, refs, load)
        return Trial(x_try, phi_try, r_try, status, s_new, hmax)

    def _assemble(
        self, x, phi, refs, elastic: bool = False, all_free: bool = False, dofs=None,
        slide_sign=None,
    ):  # fmt: skip
        """The free DOFs' tangent K = −∂f/∂q at (x, phi) as CSC, with the DOFs it
        keeps (free and with a non-zero diagonal).  With ``elastic`` sliding contacts
        take their sticking tangent (the elastic comparison pack, for stability); with
        ``all_free`` every free DOF is kept (a shifted matrix is regular anyway); or
        the given ``dofs``; ``slide_sign``: a fixed stick/slide set (contact_state)."""
        st = self._state(x, phi, refs, tangent=True, elastic=elastic, slide_sign=slide_sign)
        ci, cj = self._ci, self._cj
        cdofs = np.column_stack([3 * ci, 3 * ci + 1, 3 * ci + 2, 3 * cj, 3 * cj + 1, 3 * cj + 2])
        rows = np.repeat(cdofs, 6, axis=1).ravel()
        cols = np.tile(cdofs, (1, 6)).ravel()
        vals = -st["J"].ravel()
        wd, wk = self._wall_diagonal(x)
        if wd.size:
            rows, cols, vals = np.r_[rows, wd], np.r_[cols, wd], np.r_[vals, wk]
        ndof = 3 * self.nq
        diag = np.bincount(rows[rows == cols], weights=vals[rows == cols], minlength=ndof)
        if dofs is None:
            keep_dof = all_free | (np.abs(diag) > 1e-12 * self._kn0)
            dofs = np.flatnonzero(self._free & keep_dof)
        red = np.full(ndof, -1, dtype=np.int64)
        red[dofs] = np.arange(len(dofs))
        rr, cc = red[rows], red[cols]
        keep = (rr >= 0) & (cc >= 0)
        rr, cc, vv = rr[keep], cc[keep], vals[keep]
        nd = len(dofs)
        k = sp.csc_matrix((vv, (rr, cc)), shape=(nd, nd))
        return Tangent(k, dofs, st)

    def _factor(self, x, phi, refs, full: bool = False):
        """Factorize the free DOFs' tangent at (x, phi) for Newton, and judge the
        stability there: the symmetric part of the elastic comparison tangent
        (sliding contacts sticking: a sliding contact's non-associated tangent has an
        indefinite symmetric part that is no loss of stability) is factorized with
        diagonal pivots only (an LDLᵀ: its pivot signs are the inertia); with ``full``
        the whole tangent is factorized with SuperLU's pivoting."""
        self._lu_walls = self._wall_touch(x)  # (what a factor kept here was made with)
        if full and self._krylov and self._reuse_preconditioner(x, phi, refs):
            return
        ke, dofs, st = self._assemble(x, phi, refs, elastic=True)
        sliding = bool(np.any(st["status"] == SLIDE))
        k = None  # the actual tangent, assembled only where it is needed
        sym = ((ke + ke.T) * 0.5).tocsc()
        if (
            self.factorization == "cholmod"
            and not full
            and self.tangent == "sym"
            and self.precision == "double"
        ):
            chol = self._cholmod.factor(sym, self.pivot_tol)
            if chol is not None:  # positive definite: the factor Newton reuses
                self._keep_factor(chol, dofs, full, st, n_neg=0)
                return
            # not positive definite (or CHOLMOD refused): SuperLU's verdict and factor
        if full and sliding and self._krylov:
            # Sliding contacts make the whole tangent differ from the elastic
            # comparison pack's symmetric part by a few rows per sliding contact:
            # GMRES on the whole tangent, preconditioned by that part's LDLᵀ (which
            # gives the stability verdict too where it is positive definite), in
            # place of SuperLU's factorizations of both (the lattice's full refreshes
            # have no sliding contact and keep SuperLU)
            chol = self._cholmod.factor(sym, self.pivot_tol)
            if chol is not None:
                k = self._assemble(x, phi, refs, dofs=dofs).matrix
                self._keep_factor(KrylovSolve(k, chol), dofs, full, st, n_neg=0)
                self._prec, self._prec_dofs, self._prec_uses = chol, dofs, 0
                self._prec_status = st["status"].copy()
                self._prec_walls = self._lu_walls
                return
        lu_s = None
        n_neg, diag_ok = 1, True
        try:
            lu_s = splu(
                sym, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                options={"SymmetricMode": True},
            )  # fmt: skip
            piv = lu_s.U.diagonal()
            diag_ok = bool(np.array_equal(lu_s.perm_r, lu_s.perm_c))
            scale = float(np.abs(piv).max()) if piv.size else 1.0
            n_neg = int(np.count_nonzero(piv <= self.pivot_tol * scale))
            # A pivot at or below pivot_tol of the largest depends on the ordering
            # (the inertia does not): SuperLU's and CHOLMOD's orderings judged S48's
            # nearly singular pack at n = 50 differently.  Its eigenvalues decide.
            diag_ok = diag_ok and n_neg == 0
        except RuntimeError:
            # an exactly zero pivot: a failure of this factorization, no verdict yet
            # (the eigenvalues below give it)
            diag_ok = False
        if not diag_ok:
            # SuperLU pivoted off the diagonal, met a zero pivot or one at or below
            # pivot_tol: count the eigenvalues at or below pivot_tol·kn0 instead (of
            # the 6 nearest a small negative shift: a lower bound on the count)
            try:
                w = eigenvalues_near_zero(sym, self._kn0)
            except (RuntimeError, spla.ArpackError) as exc:
                raise MechanicsDidNotConverge(
                    "contact: the tangent's stability could not be judged: its LDLᵀ has a "
                    f"pivot at or below zero and the eigenvalue solve failed ({exc})"
                ) from exc
            n_neg = int(np.count_nonzero(w <= self.pivot_tol * self._kn0))
        # The factor Newton uses.  Where the pack is positive definite: by default the
        # symmetric part's factorization itself (one factorization per refresh); as
        # options the whole tangent (contraction per iteration ~0.005 against ~0.018
        # for the symmetric part, measured on S17 n = 50, but a second factorization)
        # and single precision (a reused factor is an approximate tangent anyway;
        # single-precision solves ~1.4x faster on their own, no faster in a run).
        # Elsewhere SuperLU's own pivoting, in double precision.
        lu = None
        if full or self.tangent == "full" or n_neg > 0 or not diag_ok:
            k = self._assemble(x, phi, refs, dofs=dofs).matrix if sliding else ke
        if n_neg == 0 and diag_ok and not full:
            single = self.precision == "single"
            tangent = (k if self.tangent == "full" else sym).astype(
                np.float32 if single else np.float64
            )
            if self.tangent == "sym" and not single:
                # (with sliding contacts: the elastic comparison pack's, the initial-
                # stiffness method of plasticity; a slow convergence brings the full
                # tangent, below)
                lu = lu_s
            else:
                try:
                    lu = splu(
                        tangent, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                        options={"SymmetricMode": True},
                    )  # fmt: skip
                except RuntimeError:
                    lu = lu_s
        if lu is None:
            # A DOF that only sliding contacts hold has no stiffness in the actual
            # tangent (an empty pivot column): a tiny one there (1e-9·kn0) keeps it
            # regular.  A tangent singular past that fails, and is regularized whole.
            dk = np.abs(k.diagonal())
            weak = dk < 1e-12 * self._kn0
            if weak.any():
                k = (k + sp.diags(np.where(weak, 1e-9 * self._kn0, 0.0))).tocsc()
            try:
                lu = splu(k, permc_spec="MMD_AT_PLUS_A")
            except RuntimeError:
                reg = sp.identity(len(dofs), format="csc") * (1e-9 * self._kn0)
                lu = splu((k + reg).tocsc(), permc_spec="MMD_AT_PLUS_A")
        self._keep_factor(lu, dofs, full, st, n_neg=n_neg)

    def _reuse_preconditioner(self, x, phi, refs) -> bool:
        """A refresh of the whole tangent for GMRES that keeps the last LDLᵀ as its
        preconditioner (the tangent itself is assembled afresh: the same Newton step
        to GMRES's tolerance) while contacts still slide, at most ``stale_changes``
        contacts changed between stick, slide and open since that LDLᵀ and it served
        fewer than 8 refreshes.  Its stability verdict is then the LDLᵀ's: the solve
        judges its end state on a fresh one."""
        prec_status = self._prec_status
        if self._prec is None or prec_status is None or len(prec_status) != len(self._ci):
            return False
        if self._prec_uses >= 8 or not self._walls_as_at(self._prec_walls, x):
            return False
        k, dofs, st = self._assemble(x, phi, refs, dofs=self._prec_dofs)
        status = st["status"]
        if not np.any(status == SLIDE):
            return False
        if int(np.count_nonzero(status != prec_status)) > self.stale_changes:
            return False
        self._prec_uses += 1
        self._keep_factor(KrylovSolve(k, self._prec), dofs, True, st, n_neg=self._n_neg)
        self._lu_walls = self._prec_walls
        self._verdict_stale = True
        return True

    def predict_motion(self, dforces):
        """The displacement change, m (Nq, 2), of a fluid force change ``dforces`` (N,
        (Nq, 2)): one solve on the tangent Newton last factorized where it keeps one
        (the direct path; with none, factorized at the current state and kept for
        Newton), else on a factor of its own at the state of the last solve, kept
        until the next (the GMRES path: Newton's preconditioner and the stability
        verdict stay as they are)."""
        if self._krylov:
            if self._predict_factor is None:
                kept = self._kept_factor()
                self._factor(self._x, self._phi, self._refs())
                self._predict_factor = (self._lu, self._lu_dofs, self._lu_dtype)
                self._restore_factor(kept)
            lu, dofs, dtype = self._predict_factor
        else:
            if self._lu is None:
                self._factor(self._x, self._phi, self._refs())
            lu, dofs, dtype = self._lu, self._lu_dofs, self._lu_dtype
        rhs = np.zeros((self.nq, 3))
        rhs[:, :2] = dforces
        dq = np.zeros(3 * self.nq)
        dq[dofs] = lu.solve(rhs.ravel()[dofs].astype(dtype, copy=False))
        return dq.reshape(-1, 3)[:, :2]

    _KEPT = ("_lu", "_lu_dofs", "_lu_age", "_lu_full", "_lu_dtype", "_lu_status", "_n_neg",
             "_verdict_stale", "factorizations")  # fmt: skip

    def _kept_factor(self) -> tuple:
        return tuple(getattr(self, k, None) for k in self._KEPT)

    def _restore_factor(self, kept: tuple) -> None:
        for k, v in zip(self._KEPT, kept, strict=True):
            setattr(self, k, v)

    def _keep_factor(self, lu, dofs, full, st, *, n_neg: int) -> None:
        """Keep ``lu`` (anything with ``solve`` and ``dtype``) as Newton's factor."""
        self._lu, self._lu_dofs, self._lu_age, self._lu_full = lu, dofs, 0, full
        self._lu_dtype = lu.dtype if isinstance(lu, (LdlFactor, KrylovSolve)) else lu.L.dtype
        self._lu_status = st["status"].copy()
        self._n_neg = n_neg
        self._verdict_stale = False
        self.factorizations += 1

    def _relax(self, load, refs, x, phi, c_floor: float = 0.0):
        """Pseudo-transient continuation (a viscous pseudo-dynamics, as the DEM
        engines' damping, stepped implicitly): (K + c·kn0·I) Δq = r with c following
        the residual (switched evolution relaxation, c ← c·res/res_prev), so it ends
        in Newton near the equilibrium.  The fallback where Newton stalls at a tiny
        load step (stick/slide/open flipping, a grain held by nothing but the fluid):
        it follows the way the pack yields to the first state in equilibrium, its
        contacts re-detected on the way.  It is judged at marks — a grain has gone
        another ``relax_move`` radii of the smallest grain (a travel mark), or another
        ``relax_steps`` steps are spent (a step mark) — by whether the unbalanced force
        fell by the factor ``relax_progress`` since the last mark where it did: while
        it does, it goes on (the steps are no budget: the force halves, so it ends);
        where it did not, at a travel mark the pack flows under this load (grains
        moving without bound: ``_relax_outcome`` "flowed"), at a step mark with the
        grains still moving it goes on toward the travel mark, and with them at rest
        it has stalled ("stalled": no equilibrium found and no motion, a solver
        failure unless the tangent shows lost stability).  ``relax_windows`` step
        marks in all (default 100) end it as "budget" (raised as a solver failure).
        The marks' (step, unbalanced force N, largest travel m) are kept in
        ``_relax_history``.  Returns what :meth:`_newton` does.

        ``c_floor`` (leaving a saddle): c stays above it, so that K + c·kn0·I stays
        positive definite where K has a negative eigenvalue above −c_floor·kn0, and
        every step goes down the energy (Newton, and a shift below that, would step
        back up to the saddle); Newton is then not tried on the way.
        """
        free = self._free
        c, res_prev = max(1.0, c_floor), np.inf
        c_min = max(self.relax_min_c, c_floor)
        lu, c_f, age, nc, dofs = None, 1.0, 0, len(self._ci), self._lu_dofs
        try_below = 1e-1 * self.spec.confining_force
        x0 = x
        rising, step, cap = 0, 0.0, 0.05 * self.a_min  # (cap: the largest step)
        prec, c_p, p_nc = None, 1.0, -1  # GMRES's LDLᵀ, its shift and contact count
        r, status, s_new, hmax = self._eval(x, phi, refs, load)
        res = float(np.abs(r[free]).max())
        mark, best, best_mark, budget = self.relax_move * self.a_min, res, res, self.relax_steps
        travel, travel_mark = 0.0, 0.0  # the largest travel now, and at the last mark
        self._relax_outcome, self._relax_history = "budget", [(0, res, 0.0)]
        last_step = self.relax_windows * self.relax_steps
        it = 0
        while it < last_step:
            it += 1
            if not np.isfinite(res):
                break
            if res < self.tol:
                self._lu = None
                self._relax_outcome = "settled"
                return Attempt(True, x, phi, status, s_new, hmax, it - 1, res)
            if res < 0.1 * try_below and c_floor == 0.0:
                # near an equilibrium stick/slide chatter can stall the path-following
                # steps: Newton from here, the history frozen at this state
                try_below = res
                self._lu = None
                out = self._newton(load, refs, x, phi)
                if out.converged:
                    self._lu = None
                    self._relax_outcome = "settled"
                    return out._replace(iterations=it + out.iterations)
            rising = rising + 1 if res > res_prev else 0
            if (self._krylov or c_floor > 0.0) and rising >= 5 and step < 0.5 * cap:
                # The unbalanced force has grown at every step for five: no overshoot
                # (that alternates) but a grain the fluid pushes off its contacts, its
                # force growing as they unload.  SER's c·res/res_prev would slow its
                # travel in step with that force (0.005 radii a step, measured: the
                # step budget ran out before ``relax_move``); speed it up instead.
                # (So too leaving a saddle, where the force grows at first by design.)
                c = max(0.5 * c, c_min)
            elif np.isfinite(res_prev):
                c = float(np.clip(c * res / res_prev, c_min, max(1e3, c_min)))
            grew = res > res_prev
            res_prev = res
            # a factorization serves a few steps while the shift stays within 2x of it
            if lu is None or grew or age >= 8 or not 0.5 < c / c_f < 2.0 or len(self._ci) != nc:
                self.factorizations += not self._krylov
                fast = self._shifted_fast(x, phi, refs, c * self._kn0) if self._krylov else None
                if fast is None:
                    tangent = self._assemble(x, phi, refs, all_free=True)
                    k, dofs = tangent.matrix, tangent.dofs
                    shift = sp.identity(len(dofs), format="csc") * (c * self._kn0)
                    ks = (k + shift).tocsc()
                    ks_sym = ((ks + ks.T) * 0.5).tocsc() if self._krylov else None
                else:
                    ks, ks_sym, dofs = fast.matrix, fast.symmetric, fast.dofs
                lu = None
                if self._krylov:
                    # GMRES on the shifted tangent, preconditioned by the LDLᵀ of its
                    # symmetric part where that is positive definite: the same step to
                    # GMRES's tolerance, without SuperLU's factorization.  That LDLᵀ
                    # serves later refreshes too while their shift stays within 4x of
                    # its own and GMRES stays quick (it sets the iterations, not the step)
                    if prec is not None and p_nc == len(self._ci) and 0.0625 < c / c_p < 16.0:
                        lu = KrylovSolve(ks, prec, rtol=RELAX_RTOL)
                    else:
                        prec = self._cholmod_shifted.factor(ks_sym, self.pivot_tol)
                        self.factorizations += 1
                        c_p, p_nc = c, len(self._ci)
                        lu = None if prec is None else KrylovSolve(ks, prec, rtol=RELAX_RTOL)
                if lu is None:
                    try:
                        lu = splu(
                            ks, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                            options={"SymmetricMode": True},
                        )  # fmt: skip
                    except RuntimeError:
                        lu = None
                        c *= 10.0
                        continue
                c_f, age, nc = c, 0, len(self._ci)
            age += 1
            dq = np.zeros(3 * self.nq)
            dq[dofs] = lu.solve(r[dofs])
            if isinstance(lu, KrylovSolve) and (
                not lu.converged or lu.last_iterations > KRYLOV_REFRESH_ITERATIONS
            ):
                prec = None  # slow: a fresh LDLᵀ at the next refresh
            step = float(np.abs(dq).max())
            if not np.isfinite(step):
                break
            if step > cap:
                dq *= cap / step
            dq = dq.reshape(-1, 3)
            x = x + dq[:, 0:2]
            phi = phi + dq[:, 2]
            r, status, s_new, hmax = self._eval(x, phi, refs, load)
            # friction follows the pseudo-time path: the history is committed at every
            # step (dissipative, as in the DEM engines), so the relaxation settles
            if self._add_new_contacts(x):  # a grain met a new neighbour on its way
                self._s = np.r_[self._s, np.zeros(len(self._ci) - len(self._s))]
                r, status, s_new, hmax = self._eval(x, phi, self._refs_at(x, phi, s_new), load)
            refs = (x[self._cj] - x[self._ci], self._lever_sum(phi), s_new.copy())
            res = float(np.abs(r[free]).max())
            best = min(best, res)
            travel = float(np.hypot(*(x - x0).T).max())
            far = travel > mark
            if far or it >= budget:
                self._relax_history.append((it, res, travel))
                budget = it + self.relax_steps
                if best < self.relax_progress * best_mark:  # progress: go on
                    best_mark, travel_mark = best, travel
                    mark = travel + self.relax_move * self.a_min if far else mark
                elif far:
                    self._relax_outcome = "flowed"  # relax_move radii without settling
                    break
                elif travel - travel_mark < RELAX_MOVING * self.a_min:
                    self._relax_outcome = "stalled"  # neither settling nor moving
                    break
                else:
                    travel_mark = travel  # still moving: on toward the travel mark
        self._lu = None
        stalled = self._relax_outcome in ("stalled", "budget") and np.isfinite(res)
        if self.active_set and stalled and c_floor == 0.0:
            # chatter at the Coulomb cap near an equilibrium: the active-set Newton
            # from here, the history committed here (contact_active); not on the way
            # off a saddle (Newton would go back up to it)
            near = self._active_set(load, refs, x, phi, slide_set(status, s_new))
            if near is not None:
                self._relax_outcome = "settled"
                self.stalls_settled += 1
                return near._replace(iterations=it + near.iterations)
        return Attempt(False, x, phi, status, s_new, hmax, it, res)
