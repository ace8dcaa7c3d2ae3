"""Compiled (numba) invasion percolation with trapping, in one pass over int32 arrays.

Forward: Prim's order from the inlet: throats ranked once by a stable radix sort
of their entry pressures (ties to the lower throat index), the frontier a
64-ary bitmap tree over the ranks.  Backward: union–find over the invasion
order reversed (Masson 2016), O(N α(N)).  The slow oracle is
:func:`hmpnm.testing.invasion.reference_invasion` (the former heapq kernels).

Compile time matters (first use): two entry points, the helpers inlined, and
only np.empty / np.zeros from NumPy's API (each NumPy function numba types
costs compile time).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.cpython.unsafe.numbers import trailing_zeros

from ._jit import kernel

SIGN = np.uint64(1) << np.uint64(63)
NEG_ZERO = SIGN  # the bits of −0.0


@kernel(nogil=True)
def sorted_throats(key):  # pragma: no cover - compiled
    """Throat indices by ascending key, ties by index (−0.0 ties with +0.0): a
    stable LSD radix sort (11-bit digits, all six histograms in one read) of the
    keys' order-preserving uint64 images; (Nt,) int32."""
    n = key.size
    bits = key.view(np.uint64)
    u = np.empty(n, dtype=np.uint64)
    idx = np.empty(n, dtype=np.int32)
    count = np.zeros((6, 2048), dtype=np.int64)
    mask = np.uint64(2047)
    for i in range(n):
        b = bits[i]
        if b == NEG_ZERO:
            b = np.uint64(0)
        v = ~b if b & SIGN else b | SIGN
        u[i] = v
        idx[i] = i
        for d in range(6):
            count[d, (v >> np.uint64(11 * d)) & mask] += 1
    u2 = np.empty(n, dtype=np.uint64)
    idx2 = np.empty(n, dtype=np.int32)
    for d in range(6):
        sh = np.uint64(11 * d)
        if n == 0 or count[d, (u[0] >> sh) & mask] == n:
            continue  # every key has this digit: the pass would not move anything
        total = 0
        for j in range(2048):
            c = count[d, j]
            count[d, j] = total
            total += c
        for i in range(n):
            j = (u[i] >> sh) & mask
            k = count[d, j]
            count[d, j] = k + 1
            u2[k] = u[i]
            idx2[k] = idx[i]
        u, u2 = u2, u
        idx, idx2 = idx2, idx
    return idx


@kernel(nogil=True, inline="always")
def _incidence(conns, rank, n_pores):  # pragma: no cover - compiled
    """Pore → incident throats as (neighbour pore, throat rank) int32 pairs, in
    rows of fixed width (the largest degree) padded with neighbour −1; rank: (Nt,)
    each throat's priority.  A row is one cache line, with no row pointer to fetch."""
    nt = conns.shape[0]
    deg = np.zeros(n_pores, dtype=np.int32)
    width = 1
    for t in range(nt):
        for e in range(2):
            p = conns[t, e]
            deg[p] += 1
            width = max(width, deg[p])
    adj = np.empty((n_pores, width, 2), dtype=np.int32)
    for p in range(n_pores):
        deg[p] = 0
        for k in range(width):
            adj[p, k, 0] = -1
    for t in range(nt):
        a = conns[t, 0]
        b = conns[t, 1]
        r = rank[t]
        adj[a, deg[a], 0] = b
        adj[a, deg[a], 1] = r
        deg[a] += 1
        adj[b, deg[b], 0] = a
        adj[b, deg[b], 1] = r
        deg[b] += 1
    return adj


@kernel(nogil=True, inline="always")
def _forward(perm, conns, n_pores, inlet):  # pragma: no cover - compiled
    """Invasion order from ``inlet``: (step (Np,) int32, −1 unreached; order (m,)
    int32; rank of the throat invaded at each step (m,), −1 for the inlet; the
    incidence rows of :func:`_incidence`).

    perm: throats in priority order.  The frontier is a set of ranks kept in a
    64-ary bitmap tree (a bit per throat per level), so push, delete and
    find-min touch one word per level; each throat enters it at most once.
    """
    nt = perm.size
    rank = np.empty(nt, dtype=np.int32)
    for r in range(nt):
        rank[perm[r]] = r
    target = np.empty(nt, dtype=np.int32)  # by rank: the pore a frontier throat leads to
    adj = _incidence(conns, rank, n_pores)
    row = adj.shape[1]
    levels = 1
    width = (nt + 63) >> 6
    while width > 1:
        levels += 1
        width = (width + 63) >> 6
    off = np.zeros(levels + 1, dtype=np.int64)
    width = (nt + 63) >> 6
    for lv in range(levels):
        off[lv + 1] = off[lv] + max(width, 1)
        width = (width + 63) >> 6
    words = np.zeros(off[levels], dtype=np.uint64)
    one = np.uint64(1)
    invaded = np.zeros(n_pores, dtype=np.uint8)
    order = np.empty(n_pores, dtype=np.int32)
    via = np.empty(n_pores, dtype=np.int32)
    m = 0
    n_in = 0
    new = inlet
    r = np.int64(-1)
    while True:
        invaded[new] = 1
        order[m] = new
        via[m] = r
        m += 1
        for k in range(row):
            o = adj[new, k, 0]
            if o < 0:
                break
            r = np.int64(adj[new, k, 1])
            if invaded[o] == 0:  # push r
                target[r] = o
                n_in += 1
                for lv in range(levels):
                    w = off[lv] + (r >> 6)
                    was = words[w]
                    words[w] = was | (one << np.uint64(r & 63))
                    if was != 0:
                        break
                    r >>= 6
            else:  # both ends invaded now (this includes the throat just taken)
                n_in -= 1
                for lv in range(levels):
                    w = off[lv] + (r >> 6)
                    words[w] &= ~(one << np.uint64(r & 63))
                    if words[w] != 0:
                        break
                    r >>= 6
        if n_in == 0:
            break
        r = np.int64(0)  # find-min; the loop above deletes it at the new pore
        for lv in range(levels - 1, -1, -1):
            r = (r << 6) | np.int64(trailing_zeros(words[off[lv] + r]))
        new = target[r]
    step = np.empty(n_pores, dtype=np.int32)
    for p in range(n_pores):
        step[p] = -1
    for s in range(m):
        step[order[s]] = s
    return step, order[:m], via[:m], adj


@kernel(nogil=True, inline="always")
def _root(link, x):  # pragma: no cover - compiled
    """Root of x's set, halving the path; link[x] ≥ 0 is a parent, < 0 a root."""
    while link[x] >= 0:
        up = link[x]
        if link[up] >= 0:
            link[x] = link[up]
        x = up
    return x


@kernel(nogil=True, inline="always")
def _trapped(step, order, adj, outlets):  # pragma: no cover - compiled
    """Trapped pores: just before its step, the pore's defending cluster holds no
    outlet.  Outlets stay escape routes once invaded (as in OpenPNM).

    One int32 per pore for the union–find: a parent index, or at a root
    −(2·size + holds an outlet)."""
    n = step.size
    rank = np.empty(n, dtype=np.int32)  # outlets count as invaded last
    link = np.empty(n, dtype=np.int32)
    trapped = np.zeros(n, dtype=np.bool_)
    for p in range(n):
        rank[p] = n + 1 if outlets[p] else step[p]
        link[p] = -3 if outlets[p] else -2
    for s in range(order.size - 1, 0, -1):
        p = order[s]
        if outlets[p]:
            continue
        rp = p
        for k in range(adj.shape[1]):
            q = adj[p, k, 0]
            if q < 0:
                break
            if rank[q] > s:
                rq = _root(link, q)
                if rq != rp:
                    a = -link[rp]
                    b = -link[rq]
                    if b < a:
                        rq, rp = rp, rq
                    link[rq] = -(((a >> 1) + (b >> 1)) << 1 | ((a | b) & 1))
                    link[rp] = rq
                    rp = rq
        if link[rp] & 1 == 0:  # −x is odd exactly when x is odd
            trapped[p] = True
    return trapped


@kernel(nogil=True)
def invade(perm, entry, conns, n_pores, inlet, outlets, trapping):  # pragma: no cover
    """Invasion percolation with (optionally) trapping from one inlet pore.

    perm: (Nt,) throats in invasion priority (:func:`sorted_throats` of the
    entry pressures, or OpenPNM's argsort); entry: (Nt,) entry pressure, Pa;
    conns: (Nt, 2).  Returns (pore_step (Np,) int64, −1 trapped or unreached;
    order (m,) int64, trapped pores left out; entry pressure overcome at each
    step of order (m,), Pa; trapped (Np,) bool).
    """
    step, order, via, adj = _forward(perm, conns, n_pores, inlet)
    if trapping:
        trapped = _trapped(step, order, adj, outlets)
    else:
        trapped = np.zeros(n_pores, dtype=np.bool_)
    pore_step = np.empty(n_pores, dtype=np.int64)
    for p in range(n_pores):
        pore_step[p] = -1
    kept = np.empty(order.size, dtype=np.int64)
    kept_entry = np.empty(order.size, dtype=np.float64)
    m = 0
    for s in range(order.size):
        p = order[s]
        if trapped[p]:
            continue
        pore_step[p] = m
        kept[m] = p
        kept_entry[m] = entry[perm[via[s]]] if s > 0 else 0.0
        m += 1
    return pore_step, kept[:m], kept_entry[:m], trapped


class Invaded(NamedTuple):
    """What :func:`invade` returns, named."""

    pore_step: np.ndarray
    """(Np,) each pore's step, −1 trapped or unreached."""
    order: np.ndarray
    """(m,) the pores in invasion order, trapped ones left out."""
    entry_pressure: np.ndarray
    """(m,) the entry pressure overcome at each step of ``order``, Pa."""
    trapped: np.ndarray
    """(Np,) bool."""


def invasion(perm, entry, conns, n_pores, inlet, outlets, trapping) -> Invaded:
    """:func:`invade` (compiled) with its results named."""
    return Invaded(*invade(perm, entry, conns, n_pores, inlet, outlets, trapping))
