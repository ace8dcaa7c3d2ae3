"""The active-set solve of one interval of the dynamic drainage engine's compiled
core: which menisci move, with the Woodbury solves of :mod:`._woodbury`.
"""

from __future__ import annotations

import numpy as np

from ._factor import set_term
from ._jit import kernel
from ._layout import (
    M_ITERS,
    M_MAXIT,
    M_NBASE,
    M_NCAND,
    M_SLOTS,
    M_STATIC_OK,
    NO_MENISCUS,
    NOT_CONVERGED,
    NOT_SPD,
    OK,
    THROAT,
)
from ._woodbury import (
    _add_dipole,
    _dense_solve,
    _meniscus_sign,
    add_slot,
    flush,
    full_solve,
    pressure_at,
    static_solve,
)


@kernel
def _any_open(is_open, cand, nc):  # pragma: no cover - compiled
    for k in range(nc):
        if is_open[cand[k]]:
            return True
    return False


@kernel
def interval(net, fac, sol, st, fs, meta, dvec):  # pragma: no cover - compiled
    """Active-set solve of the current interval.

    On success st's is_open holds the open menisci, coef the Woodbury
    coefficients and yl the base part of the pressure field p = yl + W coef
    (valid with the current slots), and dvec[k] the drive p_inv − p_def − Pc
    of candidate k.  Returns a status."""
    conns = net.conns
    invaded, g_now, is_open, cand, cand_pos = st.invaded, st.g_now, st.is_open, st.cand, st.cand_pos
    entry, g_in, coef = st.entry, st.g_in, st.coef
    W, cdel, G, ia_e, ja_e = sol.W, sol.cdel, sol.G, sol.ia_e, sol.ja_e
    nc = meta[M_NCAND]
    if nc == 0:
        return NO_MENISCUS
    if not _any_open(is_open, cand, nc):
        best = 0
        for k in range(nc):
            if entry[cand[k]] < entry[cand[best]]:
                best = k
        is_open[cand[best]] = True
    pmax = 0.0
    for k in range(nc):
        pmax = max(pmax, entry[cand[k]])
    tol0 = 1e-10 * pmax
    maxit = meta[M_MAXIT]
    ends, outlets = net.ends, net.outlets
    n = outlets.size
    yl, work = st.yl, st.work
    base_open, base_sign, base_list = st.base_open, st.base_sign, st.base_list
    loose = np.zeros(n)
    for it in range(1, maxit + 1):
        # Conductances of the candidates follow their open state.
        for k in range(nc):
            t = cand[k]
            target = g_in[t] if is_open[t] else 0.0
            if g_now[t] != target:
                g_now[t] = target
                if not set_term(THROAT, t, net, fac, sol, st, fs, meta):
                    return NOT_SPD
        if meta[M_STATIC_OK] == 0:
            static_solve(net, fac, sol, st, fs, meta)
        # Capillary terms of menisci whose open state differs from the base's:
        # through their cached column, or (no slot left) one extra solve.
        r = np.zeros(W.shape[1])
        n_loose = 0
        for k in range(nc):
            t = cand[k]
            if is_open[t] and not base_open[t]:
                c = _meniscus_sign(t, conns, invaded) * g_in[t] * entry[t]
                s_ = sol.slot_t[t]
                if s_ < 0:
                    s_ = add_slot(THROAT, t, net, fac, sol, st, meta)
                if s_ >= 0:
                    r[s_] += c
                else:
                    _add_dipole(loose, ends, t, c, n)
                    n_loose += 1
        for i in range(meta[M_NBASE]):
            t = base_list[i]
            if not (is_open[t] and cand_pos[t] >= 0):
                c = -base_sign[t] * g_in[t] * entry[t]
                s_ = sol.slot_t[t]
                if s_ < 0:
                    s_ = add_slot(THROAT, t, net, fac, sol, st, meta)
                if s_ >= 0:
                    r[s_] += c
                else:
                    _add_dipole(loose, ends, t, c, n)
                    n_loose += 1
        flush(net, fac, sol, st, meta)
        m = meta[M_SLOTS]
        ys = sol.ys
        if n_loose > 0:
            full_solve(fac, loose, n, yl, work)
            for p in range(n + 1):
                yl[p] += ys[p]
            ys = yl
            for p in range(n):
                loose[p] = 0.0
        na = 0
        act = np.empty(m, dtype=np.int64)
        for s in range(m):
            if cdel[s] != 0.0:
                act[na] = s
                na += 1
        for s in range(m):
            coef[s] = r[s]
        if na > 0:
            mat = np.empty((na, na))
            rhs = np.empty(na)
            for a in range(na):
                sa = act[a]
                acc = ys[ia_e[sa]] - ys[ja_e[sa]]
                for s in range(m):
                    acc += G[sa, s] * r[s]
                rhs[a] = cdel[sa] * acc
                for b in range(na):
                    mat[a, b] = cdel[sa] * G[sa, act[b]]
                mat[a, a] += 1.0
            z = _dense_solve(mat, rhs)
            for a in range(na):
                coef[act[a]] -= z[a]
        # Drives of every candidate meniscus.
        xmax = 0.0
        for k in range(nc):
            t = cand[k]
            i = conns[t, 0]
            j = conns[t, 1]
            xi = pressure_at(i, sol, coef, m, ys)
            xj = pressure_at(j, sol, coef, m, ys)
            if invaded[i]:
                dvec[k] = xi - xj - entry[t]
            else:
                dvec[k] = xj - xi - entry[t]
            xmax = max(xmax, abs(xi), abs(xj))
        tol = tol0 + 1e-12 * xmax
        n_viol = 0
        worst = -1
        worst_v = 0.0
        for k in range(nc):
            t = cand[k]
            v = 0.0
            if is_open[t] and dvec[k] < -tol:
                v = -dvec[k]
            elif not is_open[t] and dvec[k] > tol:
                v = dvec[k]
            if v > 0.0:
                n_viol += 1
                if v > worst_v:
                    worst_v = v
                    worst = k
        meta[M_ITERS] += 1
        if n_viol == 0:
            if n_loose == 0:
                for p in range(n + 1):
                    yl[p] = ys[p]
            return OK
        if it <= 8:
            for k in range(nc):
                t = cand[k]
                if is_open[t] and dvec[k] < -tol:
                    is_open[t] = False
                elif not is_open[t] and dvec[k] > tol:
                    is_open[t] = True
        else:
            # Guard against cycling: change only the most violated meniscus.
            t = cand[worst]
            is_open[t] = not is_open[t]
        if not _any_open(is_open, cand, nc):
            best = 0
            for k in range(nc):
                if dvec[k] > dvec[best]:
                    best = k
            is_open[cand[best]] = True
    return NOT_CONVERGED
