"""Where contact's relaxation stalls near an equilibrium: an active-set Newton.

Stick/slide ties at the Coulomb cap make the residual a kinked function of the
grains' motion; Newton and the pseudo-transient steps that re-test the cap at every
evaluation can chatter there (a contact sliding one step and sticking the next)
with the unbalanced force stuck above the tolerance and no grain moving.  The
active-set method fixes which contacts slide, and their direction, solves that
smooth problem by Newton, then applies the Coulomb test at the solution and repeats
with the set it gives, until the set no longer changes (a primal–dual active set
for the friction cone, as in Hüeber & Wohlmuth's semi-smooth Newton methods for
contact).  The history stays the one committed where the relaxation stalled, so
what it finds is an equilibrium of the contact law from that state (the one the
compiled residual tests), never a looser one.  A mixin of
:class:`~hmpnm.backends.contact.ContactBackend`.
"""

from __future__ import annotations

import numpy as np

from ._superlu import splu
from .contact_law import Attempt, generalized_forces, newton_step, slide_set

#: Rounds of the Coulomb test (a new stick/slide set each) and Newton iterations on
#: one set; where the set still changes after the rounds, no equilibrium is near.
ACTIVE_ROUNDS = 12
ACTIVE_NEWTON = 12
#: A polish, not a path: it gives up once a grain would go farther than this
#: (radii of the smallest grain) from where the relaxation stalled.
ACTIVE_REACH = 0.1


class ContactActiveSet:
    """Mixin: :meth:`_active_set`, the stall's last try before it is judged."""

    def _frozen_residual(self, x, phi, refs, load, sign):
        """The residual (3·Nq, N) with the stick/slide set ``sign`` fixed
        (:func:`~.contact_law.contact_state`'s ``slide_sign``)."""
        st = self._state(x, phi, refs, tangent=False, slide_sign=sign)
        r = np.column_stack([load, np.zeros(self.nq)]).ravel()
        r += generalized_forces(st, self._ci, self._cj, self.nq).ravel()
        self._walls_into(r, x, 0.0)
        return r

    def _frozen_newton(self, load, refs, x, phi, sign, x0):
        """Newton on the set ``sign`` from (x, phi) to the force tolerance: ((x, phi)
        or None where it is singular, does not converge or goes past
        ``ACTIVE_REACH``, and its iterations)."""
        for k in range(ACTIVE_NEWTON + 1):
            r = self._frozen_residual(x, phi, refs, load, sign)
            if float(np.abs(r[self._free]).max()) < self.tol:
                return (x, phi), k
            if k == ACTIVE_NEWTON:
                break
            tangent = self._assemble(x, phi, refs, slide_sign=sign)
            try:
                lu = splu(tangent.matrix, permc_spec="MMD_AT_PLUS_A")
            except RuntimeError:  # a grain this set holds by nothing: no equilibrium
                return None, k
            self.factorizations += 1
            dq = np.zeros(3 * self.nq)
            dq[tangent.dofs] = lu.solve(r[tangent.dofs])
            dq = newton_step(dq, self.a_min)
            if dq is None:
                return None, k + 1
            x, phi = x + dq[:, 0:2], phi + dq[:, 2]
            if float(np.hypot(*(x - x0).T).max()) > ACTIVE_REACH * self.a_min:
                return None, k + 1
        return None, ACTIVE_NEWTON

    def _violation(self, x, phi, refs) -> np.ndarray:
        """How far each contact's sticking force is from the Coulomb cap, over the cap:
        the larger, the surer the Coulomb test's verdict on it."""
        st = self._state(x, phi, refs, tangent=False, slide_sign=np.zeros(len(self._ci)))
        cap = self.mu * st["fn"]
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(cap > 0, np.abs(np.abs(st["ft"]) - cap) / cap, 0.0)

    def _active_set(self, load, refs, x, phi, seed) -> Attempt | None:
        """An equilibrium under ``load`` near (x, phi) with the history ``refs`` fixed,
        by the active-set method (module docstring), or None where there is none
        within ``ACTIVE_REACH`` radii or the rounds run out.  A round whose solution
        is further from equilibrium than the state it started from (a larger
        unbalanced force and more contacts the Coulomb test puts in another state) is
        undone and retried with the half of its set's changes the test is surest of.
        ``seed``: the first set (the relaxation's last: with the history committed
        at the stall, a contact that slid there sits on the cap, which the test
        calls sticking).  Contacts it found closing are dropped again where it finds
        no equilibrium."""
        free, x0, its = self._free, x, 0
        n0, g0 = len(self._ci), len(self._gained)
        ev = self._eval(x, phi, refs, load)
        res = float(np.abs(ev.residual[free]).max())
        held = target = seed
        flips = len(held) + 1  # (the stall's state is no set's solution)
        for _ in range(ACTIVE_ROUNDS):
            out, k = self._frozen_newton(load, refs, x, phi, target, x0)
            its += k
            if out is not None:
                xn, phin = out
                ev = self._eval(xn, phin, refs, load)
                res_n = float(np.abs(ev.residual[free]).max())
                if res_n < self.tol:
                    n_new = self._add_new_contacts(xn)
                    if not n_new:  # the set agrees with the Coulomb test: an equilibrium
                        return Attempt(
                            True, xn, phin, ev.status, ev.slip, ev.max_overlap, its, res_n
                        )
                    # a pair closed on the way: it starts with no history here
                    self._s = np.r_[self._s, np.zeros(len(self._ci) - len(self._s))]
                    refs = self._refs_with_new(refs, xn, phin, n_new)
                    ev = self._eval(xn, phin, refs, load)
                    res_n = float(np.abs(ev.residual[free]).max())
                    held, target = np.r_[held, np.zeros(n_new)], np.r_[target, np.zeros(n_new)]
                nat = slide_set(ev.status, ev.slip)
                flips_n = int(np.count_nonzero(nat != target))
                if res_n < res or flips_n < flips:  # nearer: on from there, its set next
                    x, phi, res, flips, held, target = xn, phin, res_n, flips_n, target, nat
                    continue
            changed = np.flatnonzero(target != held)
            if len(changed) <= 1:
                break
            # undone: from the state kept, half of the changes, the surest first
            surest = changed[np.argsort(-self._violation(x, phi, refs)[changed], kind="stable")]
            keep = surest[: len(changed) // 2]
            target, held_now = held.copy(), target
            target[keep] = held_now[keep]
        if len(self._ci) > n0:
            self._drop_contacts(n0, g0)
        return None
