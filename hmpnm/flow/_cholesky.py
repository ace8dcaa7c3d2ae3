"""Sparse Cholesky factorization with a fixed pattern (numba), after CSparse.

The pressure matrix of a lattice keeps its sparsity pattern for the whole run
(a shut throat is a stored zero), so the symbolic analysis (ordering,
elimination tree, pattern of L) is done once and every refactorization is a
tight numeric loop.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._jit import kernel


@kernel
def _symbolic(ap, ai, n):  # pragma: no cover - compiled
    """Elimination tree and the pattern of L of a symmetric matrix given by its upper
    triangle (CSC): returns (parent, lp, li), each column of L with its diagonal
    first and its rows rising (CSparse's cs_etree, then cs_ereach once to count the
    entries and once to place them; one kernel, so one compile at first use)."""
    parent = np.empty(n, dtype=np.int64)
    mark = np.empty(n, dtype=np.int64)  # the etree's ancestors, then the row stamps
    for k in range(n):
        parent[k] = -1
        mark[k] = -1
        for p in range(ap[k], ap[k + 1]):
            i = ai[p]
            while i != -1 and i < k:
                inext = mark[i]
                mark[i] = k
                if inext == -1:
                    parent[i] = k
                i = inext
    lp = np.zeros(n + 1, dtype=np.int64)
    for rnd in range(2):
        if rnd == 1:
            for j in range(n):  # counts (lp[j + 1]) to column starts
                lp[j + 1] += lp[j]
            li = np.empty(lp[n], dtype=np.int64)
            fill = lp[:n].copy()
        else:
            li = np.empty(0, dtype=np.int64)
            fill = lp[:0].copy()
        for k in range(n):
            mark[k] = -1
        for k in range(n):
            # Row k of L: the etree paths from the entries of column k up to k.
            mark[k] = k
            for p in range(ap[k], ap[k + 1]):
                i = ai[p]
                while i < k and mark[i] != k:
                    mark[i] = k
                    if rnd == 0:
                        lp[i + 1] += 1
                    else:
                        li[fill[i]] = k
                        fill[i] += 1
                    i = parent[i]
            if rnd == 0:
                lp[k + 1] += 1  # the diagonal
            else:
                li[fill[k]] = k
                fill[k] += 1
    return parent, lp, li


def _row_patterns(lp: NDArray[np.int64], li: NDArray[np.int64], n: int) -> tuple:
    """For each row j of L, the columns k < j holding an entry (rising) and its
    position in lx: (rp, rk, rpos), rows in CSR."""
    col = np.repeat(np.arange(n, dtype=np.int64), np.diff(lp))
    pos = np.arange(lp[n], dtype=np.int64)
    off = pos != lp[col]  # every entry but the diagonals
    rows = li[off]
    order = np.argsort(rows, kind="stable")  # within a row, columns stay rising
    rp = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=rp[1:])
    return rp, col[off][order], pos[off][order]


@kernel
def _numeric_left(lo_p, lo_i, lo_x, lp, li, rp, rk, rpos, n, lx, x):  # pragma: no cover
    """Left-looking numeric Cholesky on the fixed pattern (lp, li) of L.

    lo_p/lo_i/lo_x: the lower triangle of A in CSC (diagonal first or anywhere);
    rp/rk/rpos: row patterns of L from :func:`_row_patterns`; x: zeroed scratch (n).
    Writes lx; returns False if a pivot is not positive."""
    for j in range(n):
        for p in range(lo_p[j], lo_p[j + 1]):
            x[lo_i[p]] = lo_x[p]
        for q in range(rp[j], rp[j + 1]):
            pk = rpos[q]
            ljk = lx[pk]
            for p in range(pk, lp[rk[q] + 1]):
                x[li[p]] -= lx[p] * ljk
        d = x[j]
        if d <= 0.0:
            return False
        ljj = np.sqrt(d)
        lx[lp[j]] = ljj
        x[j] = 0.0
        for p in range(lp[j] + 1, lp[j + 1]):
            i = li[p]
            lx[p] = x[i] / ljj
            x[i] = 0.0
    return True


@kernel
def solve_into(lp, li, lx, perm, iperm, b, work, out):  # pragma: no cover - compiled
    """out[:n] = A⁻¹ b[:n] for one right-hand side, permutations included;
    ``work`` is scratch of size n."""
    n = lp.size - 1
    for k in range(n):
        work[k] = b[perm[k]]
    for j in range(n):
        yj = work[j] / lx[lp[j]]
        work[j] = yj
        for p in range(lp[j] + 1, lp[j + 1]):
            work[li[p]] -= lx[p] * yj
    for j in range(n - 1, -1, -1):
        acc = work[j]
        for p in range(lp[j] + 1, lp[j + 1]):
            acc -= lx[p] * work[li[p]]
        work[j] = acc / lx[lp[j]]
    for k in range(n):
        out[k] = work[iperm[k]]


@kernel
def _solve1(lp, li, lx, perm, iperm, b):  # pragma: no cover - compiled
    """x = A⁻¹ b for one right-hand side, permutations included."""
    x = np.empty(b.size)
    solve_into(lp, li, lx, perm, iperm, b, np.empty(b.size), x)
    return x


@kernel
def _solve_terms(lp, li, lx, parent, iperm, ia, ja):  # pragma: no cover - compiled
    """X[:, c] = A⁻¹ (e_ia[c] − e_ja[c]) (an index < 0 drops its term), all columns.

    The forward solve of each column runs only over the elimination-tree paths
    of its two nonzeros; the backward solve treats all columns together.
    Returns X in permuted order, shape (n, k).
    """
    n = lp.size - 1
    k = ia.size
    y = np.zeros((n, k))
    mark = -np.ones(n, dtype=np.int64)
    path = np.empty(n, dtype=np.int64)
    for c in range(k):
        length = 0
        for end in range(2):
            node = ia[c] if end == 0 else ja[c]
            if node < 0:
                continue
            q = iperm[node]
            y[q, c] += 1.0 if end == 0 else -1.0
            while q != -1 and mark[q] != c:
                mark[q] = c
                path[length] = q
                length += 1
                q = parent[q]
        nodes = np.sort(path[:length])
        for t in range(length):
            j = nodes[t]
            yj = y[j, c] / lx[lp[j]]
            y[j, c] = yj
            if yj != 0.0:
                for p in range(lp[j] + 1, lp[j + 1]):
                    y[li[p], c] -= lx[p] * yj
    for j in range(n - 1, -1, -1):
        for p in range(lp[j] + 1, lp[j + 1]):
            i = li[p]
            v = lx[p]
            for c in range(k):
                y[j, c] -= v * y[i, c]
        d = lx[lp[j]]
        for c in range(k):
            y[j, c] /= d
    return y


class NotPositiveDefinite(ArithmeticError):
    """The matrix handed to :class:`LaplacianCholesky` is not positive definite."""


class LaplacianCholesky:
    """L Lᵀ of network pressure matrices: a weighted Laplacian with Dirichlet pores
    eliminated (identity rows) and a diagonal ground.

    The pattern (every throat between two non-Dirichlet pores) and the
    fill-reducing ordering ``perm`` are fixed at construction; :meth:`factor`
    takes the throat conductances and pore grounds directly.
    """

    def __init__(
        self,
        conns: NDArray[np.int64],
        n_pores: int,
        dirichlet: NDArray[np.bool_],
        perm: NDArray[np.int64],
    ) -> None:
        self.n = int(n_pores)
        self.conns = np.asarray(conns, dtype=np.int64)
        self.dirichlet = np.asarray(dirichlet, dtype=bool)
        self.perm = np.asarray(perm, dtype=np.int64)
        self.iperm = np.argsort(self.perm)
        n = self.n
        i, j = self.conns[:, 0], self.conns[:, 1]
        inner = ~self.dirichlet[i] & ~self.dirichlet[j]
        self._inner = np.flatnonzero(inner)
        pi, pj = self.iperm[i[inner]], self.iperm[j[inner]]
        row = np.minimum(pi, pj)
        col = np.maximum(pi, pj)
        # Upper triangle in CSC: entries (row, col) with a diagonal in every column.
        rows = np.r_[row, np.arange(n)]
        cols = np.r_[col, np.arange(n)]
        order = np.lexsort((rows, cols))
        self._ai = rows[order].astype(np.int64)
        counts = np.bincount(cols, minlength=n)
        self._ap = np.r_[0, np.cumsum(counts)].astype(np.int64)
        slot = np.empty(order.size, dtype=np.int64)
        slot[order] = np.arange(order.size)
        self._off_slot = slot[: row.size]
        self._diag_slot = slot[row.size :]  # in permuted order
        # The pattern of L is fixed: the symbolic analysis gives it once.
        self._parent, self._lp, li = _symbolic(self._ap, self._ai, n)
        # The lower triangle in CSC, for the left-looking numeric factorization.
        lrows = np.r_[col, np.arange(n)]
        lcols = np.r_[row, np.arange(n)]
        lorder = np.lexsort((lrows, lcols))
        self._lo_i = lrows[lorder].astype(np.int64)
        self._lo_p = np.r_[0, np.cumsum(np.bincount(lcols, minlength=n))].astype(np.int64)
        lslot = np.empty(lorder.size, dtype=np.int64)
        lslot[lorder] = np.arange(lorder.size)
        self._lo_off_slot = lslot[: row.size]
        self._lo_diag_slot = lslot[row.size :]
        self._li = li
        self._rp, self._rk, self._rpos = _row_patterns(self._lp, li, n)
        self._lx: NDArray[np.float64] | None = None
        self._scratch = np.zeros(n)

    @property
    def nnz(self) -> int:
        return int(self._lp[-1])

    def factor(self, conductance: NDArray[np.float64], ground: NDArray[np.float64]) -> None:
        """Factorize the matrix of these throat conductances and pore grounds."""
        g = np.asarray(conductance, dtype=float)
        i, j = self.conns[:, 0], self.conns[:, 1]
        diag = np.zeros(self.n)
        keep_i = ~self.dirichlet[i]
        keep_j = ~self.dirichlet[j]
        np.add.at(diag, i[keep_i], g[keep_i])
        np.add.at(diag, j[keep_j], g[keep_j])
        diag += np.where(self.dirichlet, 0.0, ground)
        diag[self.dirichlet] = 1.0
        lo_x = np.empty(self._lo_i.size)
        lo_x[self._lo_off_slot] = -g[self._inner]
        lo_x[self._lo_diag_slot] = diag[self.perm]
        lx = np.zeros(self.nnz)
        ok = _numeric_left(
            self._lo_p,
            self._lo_i,
            lo_x,
            self._lp,
            self._li,
            self._rp,
            self._rk,
            self._rpos,
            self.n,
            lx,
            self._scratch,
        )
        if not ok:
            self._scratch[:] = 0.0
            raise NotPositiveDefinite("pressure matrix is not positive definite")
        self._lx = lx

    def solve_terms(self, ia: NDArray[np.int64], ja: NDArray[np.int64]) -> NDArray[np.float64]:
        """Columns A⁻¹(e_ia − e_ja) for index arrays ia, ja (−1 drops a term), shape (n, k)."""
        assert self._lx is not None, "factor() first"
        y = _solve_terms(
            self._lp,
            self._li,
            self._lx,
            self._parent,
            self.iperm,
            np.asarray(ia, dtype=np.int64),
            np.asarray(ja, dtype=np.int64),
        )
        return y[self.iperm]

    def solve(self, b: NDArray[np.float64]) -> NDArray[np.float64]:
        """A⁻¹ b for b of shape (n,)."""
        assert self._lx is not None, "factor() first"
        return _solve1(self._lp, self._li, self._lx, self.perm, self.iperm, b)
