"""Invading a pore in the dynamic drainage engine's compiled core: the candidate
menisci, their conductances, and trapping (a local search, then full searches).
"""

from __future__ import annotations

import numpy as np

from ._factor import set_term
from ._jit import kernel
from ._layout import F_STAB, LOCAL, M_NCAND, M_STAMP, M_STATIC_OK, PORE, THROAT
from ._woodbury import ensure_front, front_later, pressure_all, pressure_at


@kernel
def _cand_add(t, cand, cand_pos, meta):  # pragma: no cover - compiled
    if cand_pos[t] >= 0:
        return
    k = meta[M_NCAND]
    cand[k] = t
    cand_pos[t] = k
    meta[M_NCAND] = k + 1


@kernel
def _cand_remove(t, cand, cand_pos, meta):  # pragma: no cover - compiled
    k = cand_pos[t]
    if k < 0:
        return
    last = meta[M_NCAND] - 1
    moved = cand[last]
    cand[k] = moved
    cand_pos[moved] = k
    cand_pos[t] = -1
    meta[M_NCAND] = last


@kernel
def _locally_joined(free, k, net, st, meta, limit):  # pragma: no cover - compiled
    """Whether free[1:k] are reached from free[0] within ``limit`` pores by a
    breadth-first search over the pores neither invaded nor trapped."""
    indptr, nbrs = net.indptr, net.nbrs
    invaded, trapped, mark, queue = st.invaded, st.trapped, st.mark, st.queue
    meta[M_STAMP] += 1
    stamp = meta[M_STAMP]
    queue[0] = free[0]
    mark[free[0]] = stamp
    head, tail, found = 0, 1, 1
    while head < tail and head < limit:
        p = queue[head]
        head += 1
        for kk in range(indptr[p], indptr[p + 1]):
            q = nbrs[kk]
            if invaded[q] or trapped[q] or mark[q] == stamp:
                continue
            mark[q] = stamp
            queue[tail] = q
            tail += 1
            for f in range(1, k):
                if free[f] == q:
                    found += 1
            if found == k:
                return True
    return False


@kernel
def invade(pore, net, fac, sol, st, fs, meta, m_coef, field, have_field):  # pragma: no cover
    """Mark ``pore`` invaded; update menisci, conductances and trapping.

    Pressures of newly trapped pores are frozen from the interval's field
    (coef with m_coef slots, read before any change; ``field`` holds it already
    when ``have_field``).  Returns (ok, trapped)."""
    indptr, nbrs, thr, outlets = net.indptr, net.nbrs, net.thr, net.outlets
    invaded, trapped, frozen, ground, g_now, is_open = (
        st.invaded,
        st.trapped,
        st.frozen,
        st.ground,
        st.g_now,
        st.is_open,
    )
    cand, cand_pos, g_in, coef, mark, queue = (
        st.cand,
        st.cand_pos,
        st.g_in,
        st.coef,
        st.mark,
        st.queue,
    )
    n = outlets.size
    invaded[pore] = True
    # Trapping first, while the interval's pressures can still be read.
    n_trapped = 0
    # Every free neighbour, however many the pore has: a cluster behind any of them
    # may be the one cut off.
    k0 = indptr[pore]
    deg = indptr[pore + 1] - k0
    free = np.empty(deg, dtype=np.int64)
    nfree = 0
    for k in range(k0, k0 + deg):
        q = nbrs[k]
        if not invaded[q] and not trapped[q]:
            free[nfree] = q
            nfree += 1
    new_trapped = np.empty(0, dtype=np.int64)
    # The defending cluster the pore belonged to had an outlet other than the pore
    # (else it would be trapped already, or this is breakthrough): if its free
    # neighbours stay joined, nothing is cut off.  A small local search settles
    # that for most events; the full searches below decide the rest.
    if nfree >= 2 and not outlets[pore] and _locally_joined(free, nfree, net, st, meta, LOCAL):
        nfree = 0
    if nfree >= 2:
        found = np.empty(n, dtype=np.int64)
        nfound = 0
        for f in range(nfree):
            q0 = free[f]
            if trapped[q0]:
                continue
            meta[M_STAMP] += 1
            stamp = meta[M_STAMP]
            head = 0
            tail = 0
            queue[tail] = q0
            tail += 1
            mark[q0] = stamp
            reached = bool(outlets[q0])
            while head < tail and not reached:
                p = queue[head]
                head += 1
                for kk in range(indptr[p], indptr[p + 1]):
                    q = nbrs[kk]
                    if invaded[q] or trapped[q] or mark[q] == stamp:
                        continue
                    mark[q] = stamp
                    queue[tail] = q
                    tail += 1
                    if outlets[q]:
                        reached = True
                        break
            if not reached:
                for h in range(tail):
                    p = queue[h]
                    trapped[p] = True
                    found[nfound] = p
                    nfound += 1
        new_trapped = found[:nfound]
        n_trapped = nfound
        if nfound > 0:
            if not have_field:
                field = np.zeros(n)
                pressure_all(net, fac, sol, st, coef, m_coef, field, st.yl)
            for h in range(nfound):
                frozen[found[h]] = field[found[h]]
    # Guess which new menisci open, from the interval's pressures (saves
    # active-set iterations; the solve corrects a wrong guess).
    entry = st.entry
    # Once full, the pore joins the invading cluster: take the pressure of its
    # highest invaded neighbour.
    # With the field at hand the new front pores need no rows of W yet.
    p_here = -np.inf
    for k in range(indptr[pore], indptr[pore + 1]):
        q = nbrs[k]
        if invaded[q] and q != pore:
            pq = field[q] if have_field else pressure_at(q, sol, coef, m_coef, st.yl)
            p_here = max(p_here, pq)
    # Every free neighbour joins the front: the solve reads its row of W.
    guess = np.zeros(deg, dtype=np.bool_)
    for k in range(k0, k0 + deg):
        q = nbrs[k]
        if not invaded[q] and not trapped[q]:
            if have_field:
                front_later(q, net, fac, st, meta)
                pq = field[q]
            else:
                ensure_front(q, net, fac, sol, st, meta)
                pq = pressure_at(q, sol, coef, m_coef, st.yl)
            guess[k - k0] = p_here - pq > entry[thr[k]]
    for k in range(k0, k0 + deg):
        t = thr[k]
        q = nbrs[k]
        if invaded[q]:
            _cand_remove(t, cand, cand_pos, meta)
            is_open[t] = False
            if g_now[t] != g_in[t]:
                g_now[t] = g_in[t]
                if not set_term(THROAT, t, net, fac, sol, st, fs, meta):
                    return False, n_trapped
        elif not trapped[q]:
            _cand_add(t, cand, cand_pos, meta)
            opened = guess[k - k0]
            is_open[t] = opened
            target = g_in[t] if opened else 0.0
            if g_now[t] != target:
                g_now[t] = target
                if not set_term(THROAT, t, net, fac, sol, st, fs, meta):
                    return False, n_trapped
    for h in range(new_trapped.size):
        p = new_trapped[h]
        ground[p] = fs[F_STAB]
        if not set_term(PORE, p, net, fac, sol, st, fs, meta):
            return False, n_trapped
        for kk in range(indptr[p], indptr[p + 1]):
            t = thr[kk]
            if invaded[nbrs[kk]]:
                _cand_remove(t, cand, cand_pos, meta)
                is_open[t] = False
                if g_now[t] != 0.0:
                    g_now[t] = 0.0
                    if not set_term(THROAT, t, net, fac, sol, st, fs, meta):
                        return False, n_trapped
    if n_trapped > 0:
        meta[M_STATIC_OK] = 0
    return True, n_trapped
