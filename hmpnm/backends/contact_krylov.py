"""The contact backend's Newton off the square lattice (``full_solve = "krylov"``):
exact Newton on the whole tangent, every step solved by GMRES preconditioned by the
LDLᵀ of the elastic comparison pack's symmetric part, that LDLᵀ kept over Newton
iterations and over solves while it serves.  A mixin of
:class:`~hmpnm.backends.contact.ContactBackend` (it uses that class's state).

Why it is cheap: the preconditioner only sets how many GMRES iterations a step takes,
never the step (GMRES solves the actual tangent to 1e-8), so an LDLᵀ several solves
old still gives Newton's quadratic convergence; it is refactorized when GMRES slows
down, a contact it had closed opens, or the contact list changes other than by new
contacts between grains it holds.  The tangent itself is assembled at every
iteration, by a compiled kernel, into a sparsity pattern computed once per contact
list.  The stability verdict is the LDLᵀ's (its pivots' signs), judged again at each
such refactorization: a contact that closes only adds stiffness, and between stick
and slide the elastic comparison pack changes only through the Coulomb-capped
tangential forces, as it does under any load step."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from . import _cholmod
from ._cholmod import KrylovSolve
from .contact_law import OPEN, Attempt, Shifted, Tangent, newton_step, tangent_kernel

# a GMRES solve taking more iterations than this asks for a fresh preconditioner
KRYLOV_REFRESH_ITERATIONS = 40
#: Residuals in a row, the starting one counted, that are no new smallest
#: unbalanced force, after which Newton has failed: four steps that leave the start
#: the smallest, or five after a new smallest (stick/slide flips make it cycle: on
#: S17 on a random 2 500-grain pack every failure cycled through the same states,
#: the line search cutting each step six times, until the 30 iterations ran out;
#: none converged after this many without a new smallest force)
NEWTON_STAGNATION = 5
#: The loosest relative tolerance a Newton step is solved to by GMRES (on S17, random
#: 2 500-grain pack: 1e-2 and 1e-1 gave max |u| within 0.005 % of each other and of
#: solving every step to 0.1·tol/|r|, in 40 % less mechanics time)
FORCING_MAX = 1e-2


class ContactKrylov:
    """Newton–Krylov of :class:`ContactBackend` off the lattice."""

    def _krylov_setup(self) -> None:
        self._kpat: dict[str, Any] | None = None  # the tangent's CSC pattern
        self._kprec = None  # the LDLᵀ GMRES is preconditioned by
        self._kprec_dofs: np.ndarray | None = None
        self._kprec_open: np.ndarray | None = None  # which contacts were open at it
        self._kprec_stale = True
        self._kprec_age = 0  # solves since it was factorized
        self._kprec_ci: np.ndarray | None = None  # the contact list it was made for
        self._kprec_cj: np.ndarray | None = None
        self._kprec_walls: np.ndarray | None = None  # the DOFs walls touched at it
        self._cholmod_krylov = _cholmod.SymmetricFactorizer()  # its own symbolic analysis

    # -- assembly -------------------------------------------------------------------
    def _pattern(self, dofs: np.ndarray) -> dict[str, Any]:
        """The CSC pattern of the 6×6 contact blocks on ``dofs`` for the current
        contact list: where each block entry lands in the data array (−1: a held
        DOF) and, for the symmetric part, every entry's transposed position."""
        pat = self._kpat
        if pat is not None and pat["ci"] is self._ci and np.array_equal(pat["dofs"], dofs):
            return pat
        ci, cj = self._ci, self._cj
        cdofs = np.column_stack([3 * ci, 3 * ci + 1, 3 * ci + 2, 3 * cj, 3 * cj + 1, 3 * cj + 2])
        rows = np.repeat(cdofs, 6, axis=1).ravel()
        cols = np.tile(cdofs, (1, 6)).ravel()
        red = np.full(3 * self.nq, -1, dtype=np.int64)
        red[dofs] = np.arange(len(dofs))
        rr, cc = red[rows], red[cols]
        keep = (rr >= 0) & (cc >= 0)
        nd = len(dofs)
        lin = cc[keep] * nd + rr[keep]  # column-major: CSC order
        uniq, inv = np.unique(lin, return_inverse=True)
        indices = (uniq % nd).astype(np.int32)
        colnum = uniq // nd
        indptr = np.zeros(nd + 1, dtype=np.int32)
        np.cumsum(np.bincount(colnum, minlength=nd), out=indptr[1:])
        pos = np.full(len(rows), -1, dtype=np.int64)
        pos[keep] = inv
        # the blocks' pattern is symmetric: entry (r, c) has a twin (c, r)
        transpose = np.searchsorted(uniq, indices.astype(np.int64) * nd + colnum)
        diag_lin = np.arange(nd, dtype=np.int64) * (nd + 1)
        diag_at = np.minimum(np.searchsorted(uniq, diag_lin), len(uniq) - 1)
        found = uniq[diag_at] == diag_lin if len(uniq) else np.zeros(nd, dtype=bool)
        has_diag = bool(len(uniq)) and bool(found.all())
        pat = {
            "ci": self._ci, "dofs": dofs.copy(), "keep": keep, "pos": pos[keep],
            "indices": indices, "indptr": indptr, "nnz": len(uniq), "transpose": transpose,
            "diag_at": diag_at if has_diag else None,
            "diag_pos": np.where(found, diag_at, -1),  # (−1: no diagonal entry)
        }  # fmt: skip
        self._kpat = pat
        return pat

    def _tangent_fast(self, x, phi, refs, *, elastic: bool, dofs=None):
        """As :meth:`_assemble` (the same matrix up to the order duplicates are
        summed in and the compiled law's round-off), into the cached pattern: a
        :class:`~.contact_law.Tangent` with no state."""
        d_ref, phi_ref, s_ref = refs
        pc = self._pairs
        jac = np.empty((len(self._ci), 6, 6))
        wd, wk = self._wall_diagonal(x)
        tangent_kernel(
            x, phi, self._ci, self._cj, d_ref, phi_ref, s_ref, pc.reach, pc.radius_eq,
            pc.lever_i, pc.lever_j, self.spec.effective_modulus, self.gstar, self.mu,
            elastic, jac,
        )  # fmt: skip
        if dofs is None:
            idx = np.arange(6)
            diag = np.bincount(
                self._kpat_diag_dofs(), weights=-jac[:, idx, idx].ravel(), minlength=3 * self.nq
            )
            np.add.at(diag, wd, wk)
            dofs = np.flatnonzero(self._free & (np.abs(diag) > 1e-12 * self._kn0))
        pat = self._pattern(dofs)
        data = np.bincount(pat["pos"], weights=-jac.ravel()[pat["keep"]], minlength=pat["nnz"])
        nd = len(dofs)
        k = sp.csc_matrix((data, pat["indices"], pat["indptr"]), shape=(nd, nd))
        k = self._walls_onto(k, dofs, pat["diag_pos"], wd, wk)
        if k is None:  # a wall on a DOF with no diagonal entry in the contacts' pattern
            return self._assemble(x, phi, refs, elastic=elastic, dofs=dofs)
        return Tangent(k, dofs, None)

    def _kpat_diag_dofs(self) -> np.ndarray:
        ci, cj = self._ci, self._cj
        return np.column_stack(
            [3 * ci, 3 * ci + 1, 3 * ci + 2, 3 * cj, 3 * cj + 1, 3 * cj + 2]
        ).ravel()

    def _shifted_fast(self, x, phi, refs, shift: float):
        """The relaxation's K + shift·I on every free DOF and its symmetric part
        (:class:`~.contact_law.Shifted`); None where some free DOF has no contact (no diagonal entry
        in the pattern: the caller assembles the slow way)."""
        dofs = np.flatnonzero(self._free)
        fast = self._tangent_fast(x, phi, refs, elastic=False, dofs=dofs)
        at = self._kpat["diag_at"]
        if at is None or fast.state is not None:  # (a state: assembled the slow way)
            return None
        k = fast.matrix
        k.data[at] += shift
        return Shifted(k, self._sym_part(k), dofs)

    def _sym_part(self, k: sp.csc_matrix) -> sp.csc_matrix:
        """(K + Kᵀ)/2 on K's own (symmetric) pattern."""
        pat = self._kpat
        if k.nnz != pat["nnz"]:  # assembled the slow way (a wall on a DOF off the pattern)
            return ((k + k.T) * 0.5).tocsc()
        data = 0.5 * (k.data + k.data[pat["transpose"]])
        return sp.csc_matrix((data, pat["indices"], pat["indptr"]), shape=k.shape)

    # -- the preconditioner ---------------------------------------------------------
    def _krylov_prec(self, x, phi, refs, status) -> str | None:
        """Keep GMRES's LDLᵀ ("kept"), or factorize it afresh at (x, phi) ("fresh")
        where it is stale or no longer matches (:meth:`_kprec_matches`).  None: the
        elastic comparison pack is not positive definite here (the caller takes the
        direct path, whose SuperLU gives the verdict)."""
        if (
            self._kprec is not None
            and not self._kprec_stale
            and self._kprec_matches(status)
            and self._walls_as_at(self._kprec_walls, x)
        ):
            return "kept"
        ke, dofs, _ = self._tangent_fast(x, phi, refs, elastic=True)
        self.factorizations += 1
        chol = self._cholmod_krylov.factor(self._sym_part(ke), self.pivot_tol)
        self._kprec = chol
        if chol is None:
            return None
        self._kprec_dofs, self._kprec_open = dofs, status == OPEN
        self._kprec_ci, self._kprec_cj = self._ci, self._cj
        self._kprec_walls = self._wall_touch(x)
        self._kprec_stale, self._kprec_age = False, 0
        self._n_neg = 0
        return "fresh"

    def _kprec_matches(self, status) -> bool:
        """The LDLᵀ still serves, its verdict included: the contact list is its own
        or that list with contacts appended, no contact it had closed has opened, and
        every grain of a contact that closed since has its DOFs in it.  (A contact
        that closes adds a positive semidefinite stiffness, kn nnᵀ, kt and the
        pre-stress Fn/L ttᵀ with no history yet: it cannot take a positive definite
        tangent indefinite; one that opens can.)"""
        pci, op = self._kprec_ci, self._kprec_open
        if pci is None or op is None:
            return False
        n0, ci, cj = len(pci), self._ci, self._cj
        if len(ci) < n0 or len(status) != len(ci):
            return False
        if pci is not ci and not (
            np.array_equal(ci[:n0], pci) and np.array_equal(cj[:n0], self._kprec_cj)
        ):
            return False
        closed_now = status != OPEN
        if np.any(~op & ~closed_now[:n0]):
            return False
        new = np.flatnonzero(np.r_[closed_now[:n0] & op, np.ones(len(ci) - n0, bool)])
        if new.size == 0:
            return True
        grains = np.unique(np.r_[ci[new], cj[new]])
        need = (3 * grains[:, None] + np.arange(3)).ravel()
        need = need[self._free[need]]
        return bool(np.isin(need, self._kprec_dofs).all())

    def krylov_verdict_holds(self) -> bool:
        """Whether the preconditioner's verdict (positive definite) stands for the
        state the solve ended in (:meth:`_kprec_matches`)."""
        return (
            self._kprec is not None
            and self._kprec_matches(self._status)
            and self._walls_as_at(self._kprec_walls, self._x)
        )

    def _krylov_end_solve(self) -> None:
        """After a solve: the LDLᵀ ages; past ``refresh_every`` solves it is redone."""
        self._kprec_age += 1
        if self._kprec_age >= max(self.refresh_every, 1):
            self._kprec_stale = True

    # -- Newton ---------------------------------------------------------------------
    def _forcing(self, it: int, res: float, res_prev: float) -> float:
        """GMRES's relative tolerance for Newton's ``it``-th step: Eisenstat and
        Walker's choice 2, 0.9·(|r_k|/|r_k−1|)² (their safeguard never acts below
        ``FORCING_MAX``, the first step's), at most ``FORCING_MAX``, and no finer
        than a tenth of the force tolerance were the pack linear (nor than 1e-8)."""
        eta = FORCING_MAX if it == 1 else 0.9 * (res / res_prev) ** 2
        return min(FORCING_MAX, max(eta, 1e-8, 0.1 * self.tol / res))

    def _newton_krylov(self, load, refs, x, phi):
        """Exact Newton to equilibrium under ``load`` from (x, phi), every step by
        GMRES on the whole tangent, cut back (halved up to six times) where it raises
        the unbalanced force's 2-norm; returns what :meth:`_newton` does.  Where the
        elastic comparison pack is not positive definite, Newton has failed (with
        ``dynamic_steps`` or ``relax_steps`` = 0 the direct path goes on)."""
        free = self._free
        r, status, s_new, hmax = self._eval(x, phi, refs, load)
        res_first = float(np.abs(r[free]).max()) if free.any() else 0.0
        res = best = res_prev = res_first
        since_best = 0
        for it in range(1, self.max_newton + 1):
            res = float(np.abs(r[free]).max()) if free.any() else 0.0
            if not np.isfinite(res) or res > 1e3 * res_first:
                return Attempt(False, x, phi, status, s_new, hmax, it, res)
            if res < self.tol:
                return Attempt(True, x, phi, status, s_new, hmax, it - 1, res)
            since_best = 0 if res < best else since_best + 1
            best = min(best, res)
            if since_best >= NEWTON_STAGNATION:
                return Attempt(False, x, phi, status, s_new, hmax, it, res)
            # inexact Newton (Eisenstat & Walker's second forcing term): each step
            # solved only as far as Newton's own progress can use
            eta, res_prev = self._forcing(it, res, res_prev), res
            dq_dofs = None
            for _ in range(2):  # a GMRES solve that does not converge: a fresh LDLᵀ once
                got = self._krylov_prec(x, phi, refs, status)
                if got is None and self.dynamic_steps > 0 and self.relax_steps > 0:
                    # not positive definite on the way: Newton has failed, and the
                    # damped dynamics (contact_dynamic._yield_to, tried where Newton
                    # fails on a small load step) follows the pack downhill (S17 on
                    # a random 2 500-grain pack: SuperLU's Newton here spent 3.5 s of
                    # one solve and failed anyway)
                    return Attempt(False, x, phi, status, s_new, hmax, it, res)
                if got is None:
                    out = self._newton(load, refs, x, phi, classic=True)
                    return out._replace(iterations=it - 1 + out.iterations)
                dofs = self._kprec_dofs
                k = self._tangent_fast(x, phi, refs, elastic=False, dofs=dofs).matrix
                solver = KrylovSolve(k, self._kprec, rtol=eta)
                dq_dofs = solver.solve(r[dofs])
                self._kprec_stale = (
                    not solver.converged or solver.last_iterations > KRYLOV_REFRESH_ITERATIONS
                )
                if solver.converged or got == "fresh":
                    break
            dq = np.zeros(3 * self.nq)
            dq[dofs] = dq_dofs
            dq = newton_step(dq, self.a_min)
            if dq is None:
                return Attempt(False, x, phi, status, s_new, hmax, it, res)
            norm0 = float(np.linalg.norm(r[free]))
            for _ in range(7):
                x_try, phi_try = x + dq[:, 0:2], phi + dq[:, 2]
                r_try, st_try, s_try, h_try = self._eval(x_try, phi_try, refs, load)
                if not float(np.linalg.norm(r_try[free])) > norm0:
                    break
                dq = dq * 0.5
            x, phi, r, status, s_new, hmax = x_try, phi_try, r_try, st_try, s_try, h_try
        res = float(np.abs(r[free]).max())
        return Attempt(res < self.tol, x, phi, status, s_new, hmax, self.max_newton, res)
