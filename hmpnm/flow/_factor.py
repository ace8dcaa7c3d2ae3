"""The base matrix of the dynamic drainage engine's compiled core: its
factorization (refactorized as the new base when the Woodbury slots run out),
and the bookkeeping of the terms whose conductance changed since.
"""

from __future__ import annotations

import numpy as np

from ._cholesky import _numeric_left
from ._jit import kernel
from ._layout import (
    F_STAB,
    M_DONE,
    M_FACTORS,
    M_INLET,
    M_LEFT,
    M_NBASE,
    M_NCAND,
    M_NF,
    M_NPEND,
    M_SLOTS,
    M_STATIC_OK,
    PORE,
    THROAT,
)
from ._supernodal import numeric_super
from ._woodbury import _meniscus_sign, add_slot, ensure_front


@kernel
def factor(net, fac, sol, st, fs, meta):  # pragma: no cover - compiled
    """Factorize the current matrix as the new base (inlet stabilized); drop the
    cached columns.  Returns False if the matrix is not positive definite."""
    conns, outlets = net.conns, net.outlets
    lo_p, lo_i, off_slot, diag_slot, inner, lp = (
        fac.lo_p,
        fac.lo_i,
        fac.off_slot,
        fac.diag_slot,
        fac.inner,
        fac.lp,
    )
    li, lx, perm = fac.li, fac.lx, fac.perm
    rp, rk, rpos, scratch = fac.rp, fac.rk, fac.rpos, fac.scratch
    kind_s, idx_s, cdel, slot_t, slot_p, g_base, gr_base = (
        sol.kind_s,
        sol.idx_s,
        sol.cdel,
        sol.slot_t,
        sol.slot_p,
        sol.g_base,
        sol.gr_base,
    )
    ground, g_now = st.ground, st.g_now
    n = outlets.size
    nt = g_now.size
    inlet = meta[M_INLET]
    diag = np.zeros(n)
    for t in range(nt):
        i = conns[t, 0]
        j = conns[t, 1]
        if not outlets[i]:
            diag[i] += g_now[t]
        if not outlets[j]:
            diag[j] += g_now[t]
    for k in range(n):
        gr_base[k] = ground[k]
    gr_base[inlet] += fs[F_STAB]
    for k in range(n):
        if outlets[k]:
            diag[k] = 1.0
        else:
            diag[k] += gr_base[k]
    lo_x = np.empty(lo_i.size)
    for s in range(inner.size):
        lo_x[off_slot[s]] = -g_now[inner[s]]
    for k in range(n):
        lo_x[diag_slot[k]] = diag[perm[k]]
    if meta[M_LEFT] == 1:
        ok = _numeric_left(lo_p, lo_i, lo_x, lp, li, rp, rk, rpos, n, lx, scratch)
    else:
        ok = numeric_super(
            lo_p, lo_i, lo_x, lp, li, fac.sn_ptr, fac.up_ptr, fac.up_k, fac.up_a, fac.up_b, lx,
            fac.relmap, fac.tmp,
        )  # fmt: skip
    if not ok:
        for k in range(n):
            scratch[k] = 0.0
        return False
    for t in range(nt):
        g_base[t] = g_now[t]
    for s in range(meta[M_SLOTS]):
        if kind_s[s] == 0:
            slot_t[idx_s[s]] = -1
        else:
            slot_p[idx_s[s]] = -1
        cdel[s] = 0.0
    meta[M_SLOTS] = 0
    meta[M_DONE] = 0
    meta[M_NPEND] = 0
    meta[M_STATIC_OK] = 0
    meta[M_FACTORS] += 1
    # A new front: the inlet and the endpoints of every candidate meniscus.
    in_a, in_f, f_list = st.in_a, st.in_f, st.f_list
    for f in range(meta[M_NF]):
        in_f[f_list[f]] = False
    for j in range(n):
        in_a[j] = False
    meta[M_NF] = 0
    ensure_front(inlet, net, fac, sol, st, meta)
    cand_ = st.cand
    for k in range(meta[M_NCAND]):
        t = cand_[k]
        ensure_front(conns[t, 0], net, fac, sol, st, meta)
        ensure_front(conns[t, 1], net, fac, sol, st, meta)
    # The menisci open now carry their capillary terms in y_s from here on.
    invaded, is_open, cand = st.invaded, st.is_open, st.cand
    base_open, base_sign, base_list = st.base_open, st.base_sign, st.base_list
    for b in range(meta[M_NBASE]):
        base_open[base_list[b]] = False
    nb = 0
    for k in range(meta[M_NCAND]):
        t = cand[k]
        if is_open[t]:
            base_open[t] = True
            base_sign[t] = _meniscus_sign(t, conns, invaded)
            base_list[nb] = t
            nb += 1
    meta[M_NBASE] = nb
    s = add_slot(PORE, inlet, net, fac, sol, st, meta)
    cdel[s] = ground[inlet] - gr_base[inlet]
    return True


@kernel
def set_term(kind, idx, net, fac, sol, st, fs, meta):  # pragma: no cover - compiled
    """Record that throat (kind 0) or pore (kind 1) ``idx`` changed in st's g_now /
    ground.  Refactorizes when out of slots.  Returns False if not SPD."""
    cdel, slot_t, slot_p, g_base, gr_base = (
        sol.cdel,
        sol.slot_t,
        sol.slot_p,
        sol.g_base,
        sol.gr_base,
    )
    if kind == 0:
        delta = st.g_now[idx] - g_base[idx]
        s = slot_t[idx]
    else:
        delta = st.ground[idx] - gr_base[idx]
        s = slot_p[idx]
    if s >= 0:
        cdel[s] = delta
        return True
    if delta == 0.0:
        return True
    s = add_slot(kind, idx, net, fac, sol, st, meta)
    if s < 0:
        return factor(net, fac, sol, st, fs, meta)
    cdel[s] = delta
    return True


@kernel
def ensure_slot(t, net, fac, sol, st, fs, meta):  # pragma: no cover - compiled
    """Slot of throat t's column, adding one (refactorizing if full); −1 if not SPD."""
    s = sol.slot_t[t]
    if s >= 0:
        return s
    s = add_slot(THROAT, t, net, fac, sol, st, meta)
    if s >= 0:
        return s
    if not factor(net, fac, sol, st, fs, meta):
        return -1
    return add_slot(THROAT, t, net, fac, sol, st, meta)
