"""Where contact's implicit relaxation stalls: the DEM engines' own method, a damped
explicit dynamics of the same contact law.

The implicit pseudo-time steps of :meth:`~.contact_solve.ContactSolver._relax` are
large (up to 0.05 radii); where a pack rearranges — a grain the fluid rolls or
pushes past a neighbour, contacts opening and closing, sliding at the Coulomb cap —
a step that commits the friction history re-tests the cap far from where the
contacts actually slid, and the path can stall with the unbalanced force stuck.
Explicit steps are small enough that every contact's history follows its own
sliding, as in YADE and LIGGGHTS: central differences with Cundall's local
non-viscous damping (the force on a DOF reduced by ``DAMPING`` times its magnitude
against the DOF's velocity) and density scaling (each DOF's mass the absolute row
sum of the tangent, so that a unit step is stable: ‖M⁻¹K‖∞ ≤ 1 < 4).  The masses
are numerical only; the equilibrium it ends in is one of the same law and history
that Newton's residual tests, to the solver's force tolerance.  A mixin of
:class:`~hmpnm.backends.contact.ContactBackend`.
"""

from __future__ import annotations

import numpy as np

from ..errors import BackendError
from .contact_law import Attempt

#: Cundall's local damping coefficient (0 none, 1 quasi-static): the force on a DOF
#: is reduced by this fraction of its magnitude where it acts along the velocity.
DAMPING = 0.7
#: Steps between refreshes of the masses (the tangent stiffens as overlaps grow).
MASS_EVERY = 200
#: A DOF whose tangent row is below this fraction of its kind's median (a grain held
#: by nothing, a sliding grain's rotation) gets that fraction of the median as mass,
#: so that it moves under its force instead of shooting off.
MASS_FLOOR = 0.1
#: Judged every this many steps: it goes on while the unbalanced force fell by the
#: relaxation's ``relax_progress`` since the last mark where it did, or a grain went
#: another ``RELAX_MOVING``-like tenth of a radius.
MARK_EVERY = 1000


class ContactDynamic:
    """Mixin: :meth:`_dynamic_relax`, a stalled relaxation's last try."""

    def _setup_dynamic(self, options) -> None:
        """The ``dynamic_steps`` option (default 20000; 0: not tried)."""
        self.dynamic_steps = int(options.get("dynamic_steps", 20000))
        if self.dynamic_steps < 0:
            raise BackendError(f"contact: dynamic_steps = {self.dynamic_steps}: allowed ≥ 0")
        self.dynamic_steps_taken = 0

    def _dynamic_masses(self, x, phi, refs) -> np.ndarray:
        """Per-DOF masses (3·Nq,) for a unit step: the tangent's absolute row sums on
        the free DOFs, floored per kind (x, y, rotation); inf on fixed DOFs."""
        tangent = self._assemble(x, phi, refs, all_free=True)
        m = np.zeros(3 * self.nq)
        m[tangent.dofs] = np.asarray(abs(tangent.matrix).sum(axis=1)).ravel()
        m = m.reshape(-1, 3)
        for c in range(3):
            col = m[:, c]
            held = col[col > 0]
            floor = MASS_FLOOR * (float(np.median(held)) if held.size else 1.0)
            m[:, c] = np.maximum(col, floor)
        m = m.ravel()
        m[~self._free] = np.inf
        return m

    def _dynamic_relax(self, load, refs, x, phi, s, step0: int = 0) -> tuple[Attempt, str]:
        """Damped explicit dynamics under ``load`` from (x, phi) with the history
        ``refs`` committed there (``s`` its slip), contacts re-detected on the way.
        Returns the last state's :class:`Attempt` and how it ended: "settled" (the
        unbalanced force below the tolerance), "flowed" (a grain went ``relax_move``
        radii without settling) or "stalled" (neither settling nor moving at a mark,
        or ``dynamic_steps`` spent).  Its marks join ``_relax_history``, their steps
        counted on from ``step0`` (the relaxation's last)."""
        free = self._free
        x0 = x
        m = self._dynamic_masses(x, phi, refs)
        v = np.zeros(3 * self.nq)
        r, status, s_new, hmax = self._eval(x, phi, refs, load)
        res = float(np.abs(r[free]).max())
        best_mark, travel_mark = res, 0.0
        try_below = 1e-1 * self.spec.confining_force
        for it in range(1, self.dynamic_steps + 1):
            if not np.isfinite(res):
                return Attempt(False, x, phi, status, s_new, hmax, it, res), "stalled"
            if res < self.tol:
                return Attempt(True, x, phi, status, s_new, hmax, it - 1, res), "settled"
            if res < 0.1 * try_below:
                # near an equilibrium: Newton from here, the history frozen here (the
                # damped steps' last digits go slowly where contacts sit at the cap)
                try_below = res
                self._lu = None
                out = self._newton(load, refs, x, phi)
                self._lu = None
                if out.converged:
                    return out._replace(iterations=it + out.iterations), "settled"
            # commit the history at this state: the step's sliding is the next one's
            refs = (x[self._cj] - x[self._ci], self._lever_sum(phi), s_new.copy())
            f = np.where(free, r, 0.0)
            v += (f - DAMPING * np.abs(f) * np.sign(v)) / m
            dq = v.reshape(-1, 3)
            x = x + dq[:, 0:2]
            phi = phi + dq[:, 2]
            n_new = self._add_new_contacts(x)
            if n_new:  # they close with no history where they closed
                refs = self._refs_with_new(refs, x, phi, n_new)
                self._s = np.r_[self._s, np.zeros(n_new)]
            if n_new or it % MASS_EVERY == 0:
                m = self._dynamic_masses(x, phi, refs)
            r, status, s_new, hmax = self._eval(x, phi, refs, load)
            res = float(np.abs(r[free]).max())
            if it % MARK_EVERY == 0:
                travel = float(np.hypot(*(x - x0).T).max())
                self._relax_history.append((step0 + it, res, travel))
                if travel > self.relax_move * self.a_min:
                    return Attempt(False, x, phi, status, s_new, hmax, it, res), "flowed"
                if res < self.relax_progress * best_mark:
                    best_mark, travel_mark = res, travel
                elif travel - travel_mark < 0.1 * self.a_min:
                    break
                else:
                    travel_mark = travel
        return Attempt(False, x, phi, status, s_new, hmax, self.dynamic_steps, res), "stalled"
