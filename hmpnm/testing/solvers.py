"""Pressure solves of the reference drainage engine (oracle), with low-rank updates.

The pressure matrix is the weighted graph Laplacian of the conducting throats
with Dirichlet rows (outlets) eliminated symmetrically, plus an optional
diagonal "ground" per pore.  Between filling events only a few throats change
conductance, so :class:`LowRankSolver` keeps one sparse LU factorization of a
base matrix B and applies the changes exactly with the Sherman–Morrison–
Woodbury identity, caching B⁻¹u for every changed throat.  It refactors when
the number of changes grows past a bound.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from ..network import fill_reducing_order, laplacian

FloatArray = NDArray[np.float64]


class LowRankSolver:
    """Solve (B + Σ c_k u_k u_kᵀ) x = b exactly, B factorized once.

    Keys name the rank-one terms: ``("t", t)`` is throat t's dipole
    u = e_i − e_j (Dirichlet ends dropped), ``("p", k)`` the unit vector of
    pore k.  Right-hand sides are given the same way, as combinations of keys,
    plus a "static" part whose B⁻¹ is computed once per version; so a solve
    needs no new triangular solve once the keys' columns B⁻¹u are cached.
    Columns are stored contiguously with G = UᵀB⁻¹U kept up to date, and
    x = y − W (I + C G)⁻¹ C Uᵀ y (Woodbury; c may be zero).
    """

    def __init__(
        self,
        conns: NDArray[np.int64],
        n_pores: int,
        dirichlet: NDArray[np.bool_],
        max_rank: int = 64,
        order: NDArray[np.int64] | None = None,
        stabilizer: dict[int, float] | None = None,
    ) -> None:
        """``stabilizer`` {pore: ground} is added to every base matrix and taken off
        again by a rank-one term, so that a base is never singular even where the
        true matrix momentarily is."""
        from ..flow._cholesky import LaplacianCholesky

        self.conns = np.asarray(conns, dtype=np.int64)
        self.n = int(n_pores)
        self.dirichlet = np.asarray(dirichlet, dtype=bool)
        ends = self.conns.copy()
        ends[self.dirichlet[ends]] = self.n  # a zero row stands for a dropped end
        self.ends = ends
        self.cap = int(max_rank)
        if order is None:
            order = fill_reducing_order(self.conns, self.n, self.dirichlet)
        self.chol = LaplacianCholesky(self.conns, self.n, self.dirichlet, order)
        self.factorizations = 0
        self.triangular_solves = 0
        self.g_base: FloatArray = np.zeros(len(conns))
        self.ground_base: FloatArray = np.zeros(self.n)
        self._w = np.zeros((self.n + 1, self.cap))
        self._g = np.zeros((self.cap, self.cap))
        self._ia = np.full(self.cap, self.n, dtype=np.int64)
        self._ja = np.full(self.cap, self.n, dtype=np.int64)
        self._c = np.zeros(self.cap)
        self._slot: dict[tuple[str, int], int] = {}
        self._m = 0
        self._static: tuple[int, FloatArray] | None = None
        self._pending: dict[tuple[str, int], float] = {}
        self.stabilizer = dict(stabilizer or {})

    # -- factorization ---------------------------------------------------------
    def factor(self, conductance: FloatArray, ground: FloatArray) -> None:
        """Make (conductance, ground) the current matrix: factorize it as the base."""
        base_ground = np.array(ground, dtype=float)
        for k, v in self.stabilizer.items():
            base_ground[k] += v
        self.chol.factor(conductance, base_ground)
        self.factorizations += 1
        self.g_base = np.array(conductance, dtype=float)
        self.ground_base = base_ground
        self._slot.clear()
        self._pending.clear()
        self._m = 0
        self._c[:] = 0.0
        self._static = None
        for k in self.stabilizer:
            self.set_ground(k, float(ground[k]))

    def current(self) -> tuple[FloatArray, FloatArray]:
        """The conductances and grounds of the current (modified) matrix."""
        g = self.g_base.copy()
        ground = self.ground_base.copy()
        deltas = [(key, self._c[slot]) for key, slot in self._slot.items()]
        deltas += list(self._pending.items())
        for (kind, idx), delta in deltas:
            if kind == "t":
                g[idx] += delta
            else:
                ground[idx] += delta
        return g, ground

    def refactor(self) -> None:
        """Fold every modification into a new base factorization."""
        self.factor(*self.current())

    def base_solve(self, b: FloatArray) -> FloatArray:
        """B⁻¹ b for one (N,) right-hand side."""
        self.triangular_solves += 1
        return self.chol.solve(b)

    # -- modifications ---------------------------------------------------------
    def set_throat(self, t: int, g_new: float) -> None:
        """Throat t now conducts g_new (m³/(s·Pa)); 0 means it is shut."""
        self._set(("t", int(t)), float(g_new) - float(self.g_base[t]))

    def set_ground(self, k: int, value: float) -> None:
        """Pore k's diagonal ground conductance is now ``value``."""
        self._set(("p", int(k)), float(value) - float(self.ground_base[k]))

    def _set(self, key: tuple[str, int], delta: float) -> None:
        slot = self._slot.get(key)
        if slot is None:
            # Columns of new terms are computed together at the next solve.
            if delta == 0.0:
                self._pending.pop(key, None)
            else:
                self._pending[key] = delta
            return
        self._c[slot] = delta

    def needs_refactor(self, spare: int = 8) -> bool:
        """True when fewer than ``spare`` column slots are left."""
        return self._m + len(self._pending) > self.cap - spare

    def _add_many(self, keys: list[tuple[str, int]]) -> None:
        """Give every pending term and every key in ``keys`` a column."""
        requested = keys
        keys = [k for k in dict.fromkeys([*self._pending, *keys]) if k not in self._slot]
        if not keys:
            return
        if self._m + len(keys) > self.cap:
            if self._m == 0 and len(keys) > self.cap:
                raise OverflowError(f"LowRankSolver: {len(keys)} new terms exceed max_rank")
            self.refactor()
            self._add_many(requested)
            return
        m0 = self._m
        for n_, key in enumerate(keys):
            kind, idx = key
            if kind == "t":
                ia, ja = self.ends[idx]
            else:
                ia, ja = (self.n if self.dirichlet[idx] else idx), self.n
            self._ia[m0 + n_], self._ja[m0 + n_] = ia, ja
            self._slot[key] = m0 + n_
        m1 = m0 + len(keys)
        ia = np.where(self._ia[m0:m1] == self.n, -1, self._ia[m0:m1])
        ja = np.where(self._ja[m0:m1] == self.n, -1, self._ja[m0:m1])
        self.triangular_solves += len(keys)
        self._w[: self.n, m0:m1] = self.chol.solve_terms(ia, ja)
        self._m = m1
        for key in keys:
            if key in self._pending:
                self._c[self._slot[key]] = self._pending.pop(key)
        ia, ja = self._ia[:m1], self._ja[:m1]
        block = self._w[ia[m0:m1], :m1] - self._w[ja[m0:m1], :m1]
        self._g[m0:m1, :m1] = block
        self._g[:m1, m0:m1] = block.T

    def _solve_vector(self, terms: dict[tuple[str, int], float]) -> FloatArray:
        """B⁻¹ Σ coef·u_key as an (N+1,) vector (last entry 0)."""
        b = np.zeros(self.n)
        for (kind, idx), coef in terms.items():
            if kind == "t":
                i, j = self.ends[idx]
                if i < self.n:
                    b[i] += coef
                if j < self.n:
                    b[j] -= coef
            elif not self.dirichlet[idx]:
                b[idx] += coef
        y = np.zeros(self.n + 1)
        y[: self.n] = self.base_solve(b)
        return y

    def solve(
        self,
        rhs: dict[tuple[str, int], float],
        static: tuple[int, dict[tuple[str, int], float]] | None = None,
        rows: NDArray[np.int64] | None = None,
    ) -> FloatArray:
        """x = (B + Σ c uuᵀ)⁻¹ b with b = Σ_key coef·u_key over ``rhs`` (plus the
        static terms); only the entries ``rows`` if given."""
        self._add_many([])
        m = self._m
        r = np.zeros(m)
        loose: dict[tuple[str, int], float] = {}
        for key, coef in rhs.items():
            slot = self._slot.get(key)
            if slot is None:
                loose[key] = coef
            else:
                r[slot] += coef
        y_static = np.zeros(self.n + 1)
        if static is not None:
            version, terms = static
            if self._static is None or self._static[0] != version:
                self._static = (version, self._solve_vector(terms))
            y_static = self._static[1]
        if loose:
            # Terms without a cached column: one solve of their sum.
            y_static = y_static + self._solve_vector(loose)
        w = self._w[:, :m]
        active = np.flatnonzero(self._c[:m])
        if active.size == 0:
            coef = r
        else:
            c = self._c[active]
            ia, ja = self._ia[active], self._ja[active]
            # Uᵀy with y = y_static + W r, for the active terms only.
            uty = (y_static[ia] - y_static[ja]) + self._g[active, :m] @ r
            mat = self._g[np.ix_(active, active)] * c[:, None]
            mat[np.diag_indices_from(mat)] += 1.0
            z = np.linalg.solve(mat, c * uty)
            coef = r.copy()
            coef[active] -= z
        if rows is None:
            return (y_static[: self.n] + w[: self.n] @ coef) if m else y_static[: self.n].copy()
        return y_static[rows] + (w[rows] @ coef if m else 0.0)


class DirectSolver:
    """The slow, obvious twin of :class:`LowRankSolver`: assembles the full matrix
    and factorizes it for every solve.  The test oracle."""

    def __init__(
        self, conns: NDArray[np.int64], n_pores: int, dirichlet: NDArray[np.bool_], **_: object
    ) -> None:
        self.conns = np.asarray(conns, dtype=np.int64)
        self.n = int(n_pores)
        self.dirichlet = np.asarray(dirichlet, dtype=bool)
        self.g = np.zeros(len(conns))
        self.ground = np.zeros(self.n)
        self.factorizations = 0
        self.triangular_solves = 0

    def factor(self, conductance: FloatArray, ground: FloatArray) -> None:
        self.g = np.array(conductance, dtype=float)
        self.ground = np.array(ground, dtype=float)

    def set_throat(self, t: int, g_new: float) -> None:
        self.g[t] = g_new

    def set_ground(self, k: int, value: float) -> None:
        self.ground[k] = value

    def needs_refactor(self, spare: int = 0) -> bool:
        return False

    def _add_term(self, b: FloatArray, key: tuple[str, int], coef: float) -> None:
        kind, idx = key
        if kind == "t":
            i, j = self.conns[idx]
            if not self.dirichlet[i]:
                b[i] += coef
            if not self.dirichlet[j]:
                b[j] -= coef
        elif not self.dirichlet[idx]:
            b[idx] += coef

    def solve(
        self,
        rhs: dict[tuple[str, int], float],
        static: tuple[int, dict[tuple[str, int], float]] | None = None,
        rows: NDArray[np.int64] | None = None,
    ) -> FloatArray:
        b = np.zeros(self.n)
        for key, coef in rhs.items():
            self._add_term(b, key, coef)
        for key, coef in (static[1] if static else {}).items():
            self._add_term(b, key, coef)
        a = laplacian(self.conns, self.g, self.n, self.dirichlet, self.ground)
        self.factorizations += 1
        x = spla.spsolve(a, b)
        return x if rows is None else x[rows]
