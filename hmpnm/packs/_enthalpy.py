"""The Hertz disk-pack enthalpy of ``random_pack`` (dimensionless, as
:mod:`hmpnm.packs._relax`): neighbour pairs by a cell list, overlaps with grains
and walls, the energy, its gradient and Hessian."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
from numba import njit
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

WALLS = ("left", "right", "bottom", "top")


@njit(cache=True)
def _cell_pairs(x, radii, skin, cell):  # pragma: no cover - compiled
    """Pairs (i < j) with |x_j − x_i| < a_i + a_j + skin, by a cell list of size ``cell``."""
    n = x.shape[0]
    x0 = x[:, 0].min()
    y0 = x[:, 1].min()
    nx = int((x[:, 0].max() - x0) / cell) + 1
    ny = int((x[:, 1].max() - y0) / cell) + 1
    cid = np.empty(n, dtype=np.int64)
    for i in range(n):
        cx = int((x[i, 0] - x0) / cell)
        cy = int((x[i, 1] - y0) / cell)
        cid[i] = cy * nx + cx
    order = np.argsort(cid, kind="mergesort")
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    for i in range(n):
        start[cid[i] + 1] += 1
    for k in range(nx * ny):
        start[k + 1] += start[k]
    cap = 8 * n + 16
    out = np.empty((cap, 2), dtype=np.int64)
    m = 0
    for i in range(n):
        cx = cid[i] % nx
        cy = cid[i] // nx
        for oy in range(max(cy - 1, 0), min(cy + 2, ny)):
            for ox in range(max(cx - 1, 0), min(cx + 2, nx)):
                c = oy * nx + ox
                for q in range(start[c], start[c + 1]):
                    j = order[q]
                    if j <= i:
                        continue
                    dx = x[j, 0] - x[i, 0]
                    dy = x[j, 1] - x[i, 1]
                    cut = radii[i] + radii[j] + skin
                    if dx * dx + dy * dy < cut * cut:
                        if m == cap:
                            bigger = np.empty((2 * cap, 2), dtype=np.int64)
                            bigger[:m] = out[:m]
                            out = bigger
                            cap *= 2
                        out[m, 0] = i
                        out[m, 1] = j
                        m += 1
    return out[:m].copy()


def candidate_pairs(x: FloatArray, radii: FloatArray, skin: float) -> IntArray:
    """Grain pairs (i < j, by i then as found) whose surfaces are closer than ``skin``."""
    return _cell_pairs(
        np.ascontiguousarray(x, dtype=np.float64),
        radii,
        float(skin),
        2.0 * float(radii.max()) + skin,
    )


def pair_overlaps(x: FloatArray, radii: FloatArray, pairs: IntArray) -> FloatArray:
    """Overlap δ = a_i + a_j − |x_j − x_i| of each pair (negative: a gap)."""
    d = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    return radii[pairs[:, 0]] + radii[pairs[:, 1]] - d


def wall_overlaps(x: FloatArray, radii: FloatArray, box: FloatArray) -> FloatArray:
    """Overlap of every grain with the walls left, right, bottom, top, (N, 4)."""
    return np.stack(
        [radii - x[:, 0], radii - (box[0] - x[:, 0]), radii - x[:, 1], radii - (box[1] - x[:, 1])],
        axis=1,
    )


@njit(cache=True)
def _hertz_pairs(x, radii, pairs, rstar, c, gx):  # pragma: no cover - compiled
    """Σ (2/5) c √R* δ^{5/2} over overlapping pairs; adds ∂U/∂x into gx (zeroed here)."""
    gx[:] = 0.0
    energy = 0.0
    for k in range(pairs.shape[0]):
        i, j = pairs[k, 0], pairs[k, 1]
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        r = np.sqrt(dx * dx + dy * dy)
        delta = radii[i] + radii[j] - r
        if delta > 0.0:
            f = c * np.sqrt(rstar[k] * delta) * delta
            energy += 0.4 * f * delta
            fr = f / r
            gx[i, 0] += fr * dx
            gx[i, 1] += fr * dy
            gx[j, 0] -= fr * dx
            gx[j, 1] -= fr * dy
    return energy


@njit(cache=True)
def _hertz_walls(x, radii, box, c, gx, gbox):  # pragma: no cover - compiled
    """Σ (2/5) c √a δ^{5/2} over grain–wall overlaps; adds ∂U/∂x into gx and the walls'
    pull −Σ F (right, top) into gbox."""
    energy = 0.0
    for i in range(x.shape[0]):
        a = radii[i]
        sa = c * np.sqrt(a)
        for k in range(2):
            lo = a - x[i, k]
            hi = a - (box[k] - x[i, k])
            if lo > 0.0:
                f = sa * lo * np.sqrt(lo)
                energy += 0.4 * f * lo
                gx[i, k] -= f
            if hi > 0.0:
                f = sa * hi * np.sqrt(hi)
                energy += 0.4 * f * hi
                gx[i, k] += f
                gbox[k] -= f
    return energy


@njit(cache=True)
def _two_largest_moves(x, x_ref):  # pragma: no cover - compiled
    """Sum of the two largest |x_i − x_ref_i|."""
    m1 = 0.0
    m2 = 0.0
    for i in range(x.shape[0]):
        dx = x[i, 0] - x_ref[i, 0]
        dy = x[i, 1] - x_ref[i, 1]
        d = np.sqrt(dx * dx + dy * dy)
        if d > m1:
            m2 = m1
            m1 = d
        elif d > m2:
            m2 = d
    return m1 + m2


@dataclass
class State:
    """What one evaluation of the enthalpy found (dimensionless)."""

    enthalpy: float
    grad_x: FloatArray  # ∂H/∂x, (N, 2)
    grad_box: FloatArray  # ∂H/∂(Lx, Ly), (2,)


class Enthalpy:
    """H(x, L) = Σ_contacts (2/5) c √R* δ^{5/2} + Lx·Ly over grain centres and box.

    Keeps a neighbour list built with a skin and rebuilds it whenever the grains have
    moved so far since the last build that a pair outside the list could touch, so
    every evaluation is exact whatever point a line search asks for."""

    def __init__(self, radii: FloatArray, c: float, skin: float) -> None:
        self.radii = radii
        self.c = c
        self.skin = skin
        self.x_ref: FloatArray | None = None
        self.pairs = np.zeros((0, 2), dtype=np.int64)
        self.rstar = np.zeros(0)
        self.builds = 0

    def _moved(self, x: FloatArray) -> float:
        """Sum of the two largest displacements since the last build: a pair's surface
        gap has shrunk by at most this much."""
        return float(_two_largest_moves(x, self.x_ref))

    def neighbours(self, x: FloatArray) -> IntArray:
        """The current candidate pairs for positions x (rebuilt if stale)."""
        if self.x_ref is None or self._moved(x) > self.skin:
            self.pairs = candidate_pairs(x, self.radii, self.skin)
            ai, aj = self.radii[self.pairs[:, 0]], self.radii[self.pairs[:, 1]]
            self.rstar = ai * aj / (ai + aj)
            self.x_ref = x.copy()
            self.builds += 1
        return self.pairs

    def evaluate(self, x: FloatArray, box: FloatArray) -> State:
        """Enthalpy and its gradient at grain centres x (N, 2) and box (Lx, Ly)."""
        pairs = self.neighbours(x)
        a, c = self.radii, self.c
        gx = np.empty_like(x)
        energy = _hertz_pairs(x, a, pairs, self.rstar, c, gx)
        gbox = np.array([box[1], box[0]])  # the pressure term's ∂(Lx·Ly)/∂L
        energy += _hertz_walls(x, a, np.asarray(box, dtype=np.float64), c, gx, gbox)
        return State(energy + float(box[0] * box[1]), gx, gbox)

    def hessian(self, x: FloatArray, box: FloatArray) -> scipy.sparse.csr_matrix:
        """Sparse Hessian of H over (x_0, y_0, …, x_{N−1}, y_{N−1}, Lx, Ly)."""
        pairs = self.neighbours(x)
        a, c, n = self.radii, self.c, x.shape[0]
        d = x[pairs[:, 1]] - x[pairs[:, 0]]
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        delta = a[pairs[:, 0]] + a[pairs[:, 1]] - r
        on = delta > 0
        p, d, r, delta, rs = pairs[on], d[on], r[on], delta[on], self.rstar[on]
        sq = c * np.sqrt(rs * delta)
        f, k = sq * delta, 1.5 * sq
        nv = d / r[:, None]
        # k n nᵀ − (F/r)(I − n nᵀ): normal stiffness and the rotating normal's term
        nn = nv[:, :, None] * nv[:, None, :]
        blk = (k + f / r)[:, None, None] * nn - (f / r)[:, None, None] * np.eye(2)[None]
        rows, cols, vals = [], [], []
        for s_i, s_j, sign in ((0, 0, 1.0), (1, 1, 1.0), (0, 1, -1.0), (1, 0, -1.0)):
            gi, gj = p[:, s_i], p[:, s_j]
            for u in range(2):
                for v in range(2):
                    rows.append(2 * gi + u)
                    cols.append(2 * gj + v)
                    vals.append(sign * blk[:, u, v])
        w = np.maximum(wall_overlaps(x, a, box), 0.0)
        kw = 1.5 * c * np.sqrt(a[:, None] * w)
        idx = np.arange(n)
        lx, ly = 2 * n, 2 * n + 1
        # left/bottom: k on the grain's coordinate; right/top: k [[1, −1], [−1, 1]] with L
        rows += [2 * idx, 2 * idx + 1, 2 * idx, 2 * idx, np.full(n, lx)]
        cols += [2 * idx, 2 * idx + 1, 2 * idx, np.full(n, lx), 2 * idx]
        vals += [kw[:, 0], kw[:, 2], kw[:, 1], -kw[:, 1], -kw[:, 1]]
        rows += [np.full(n, lx), 2 * idx + 1, 2 * idx + 1, np.full(n, ly), np.full(n, ly)]
        cols += [np.full(n, lx), 2 * idx + 1, np.full(n, ly), 2 * idx + 1, np.full(n, ly)]
        vals += [kw[:, 1], kw[:, 3], -kw[:, 3], -kw[:, 3], kw[:, 3]]
        rows += [np.array([lx, ly])]
        cols += [np.array([ly, lx])]
        vals += [np.ones(2)]
        m = 2 * n + 2
        h = scipy.sparse.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(m, m)
        )
        return h.tocsr()
