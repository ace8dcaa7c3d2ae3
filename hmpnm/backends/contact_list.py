"""The contact backend's contact list (MODEL.md §11): the neighbour search for
contacts that close as grains move, and forgetting those a relaxation that did not
settle added.  A mixin of :class:`~hmpnm.backends.contact.ContactBackend` (it uses
that class's state)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .contact_krylov import ContactKrylov
from .contact_law import OPEN


class ContactList(ContactKrylov):
    """The contact list's upkeep of :class:`ContactBackend`."""

    def _rebuild_candidates(self):
        """Pairs that are no contact yet but within 2·a_max + 2·skin: only they can
        close before some grain has moved a skin."""
        reach = 2.0 * self.a_max + 2.0 * self.skin
        pairs = cKDTree(self._x).query_pairs(reach, output_type="ndarray")
        pairs = pairs.astype(np.int64).reshape(-1, 2)
        keys = pairs[:, 0] * self.nq + pairs[:, 1]
        self._cand = pairs[~np.isin(keys, self._keys)]
        self._x_cand = self._x.copy()

    def _closed_outside(self, x) -> np.ndarray:
        """(k, 2) pairs closed at x (centres nearer than a_i + a_j) that are neither
        contacts nor candidates."""
        pairs = cKDTree(x).query_pairs(2.0 * self.a_max, output_type="ndarray")
        pairs = pairs.astype(np.int64).reshape(-1, 2)
        d = x[pairs[:, 1]] - x[pairs[:, 0]]
        pairs = pairs[np.hypot(d[:, 0], d[:, 1]) < self._radii[pairs].sum(axis=1)]
        keys = pairs[:, 0] * self.nq + pairs[:, 1]
        known = np.r_[self._keys, self._cand[:, 0] * self.nq + self._cand[:, 1]]
        return pairs[~np.isin(keys, known)]

    def _add_new_contacts(self, x) -> int:
        """Contacts that closed (centres nearer than a_i + a_j) and are not in the list
        yet."""
        moved = x - self._x_cand
        if float(np.abs(moved).max()) > self.skin:
            reach = 2.0 * self.a_max + 2.0 * self.skin
            pairs = cKDTree(x).query_pairs(reach, output_type="ndarray")
            pairs = pairs.astype(np.int64).reshape(-1, 2)
            keys = pairs[:, 0] * self.nq + pairs[:, 1]
            self._cand = pairs[~np.isin(keys, self._keys)]
            self._x_cand = x.copy()
        elif float(np.hypot(*moved.T).max()) > self.skin:
            # under a skin along each axis but more in all: a pair outside the
            # candidates may have closed.  Those are appended (the candidates' order,
            # hence the contacts', stays the one the lattice's results were pinned on)
            self._cand = np.r_[self._cand, self._closed_outside(x)]
        c = self._cand
        if len(c) == 0:
            return 0
        d = x[c[:, 1]] - x[c[:, 0]]
        close = np.hypot(d[:, 0], d[:, 1]) < self._radii[c[:, 0]] + self._radii[c[:, 1]]
        if not close.any():
            return 0
        arr = c[close]
        self._cand = c[~close]
        self._ci = np.r_[self._ci, arr[:, 0]]
        self._cj = np.r_[self._cj, arr[:, 1]]
        self._update_pairs()
        self._lattice = np.r_[self._lattice, np.zeros(len(arr), dtype=bool)]
        self._status = np.r_[self._status, np.full(len(arr), OPEN)]
        self._keys = np.sort(np.r_[self._keys, arr[:, 0] * self.nq + arr[:, 1]])
        self._gained.extend((int(i), int(j)) for i, j in arr)
        self._lu = None
        return len(arr)

    def _refs_with_new(self, refs, x, phi, n_new: int):
        """``refs`` with the last ``n_new`` contacts appended: they start with no
        history at the state (x, phi) they closed in."""
        ci, cj = self._ci[-n_new:], self._cj[-n_new:]
        return (
            np.r_[refs[0], x[cj] - x[ci]],
            np.r_[refs[1], self._lever_sum(phi)[-n_new:]],
            np.r_[refs[2], np.zeros(n_new)],
        )

    def _drop_contacts(self, n_keep: int, g_keep: int) -> None:
        """Forget the contacts added after the first ``n_keep`` (a relaxation that
        did not settle: the state goes back to the last equilibrium)."""
        self._ci, self._cj = self._ci[:n_keep], self._cj[:n_keep]
        self._update_pairs()
        self._lattice, self._status = self._lattice[:n_keep], self._status[:n_keep]
        self._s = self._s[:n_keep]
        self._keys = np.sort(self._ci * self.nq + self._cj)
        del self._gained[g_keep:]
        self._lu = None
        self._rebuild_candidates()
