"""One pore-filling event of the dynamic drainage engine's compiled core, and the
compiled loop of events to breakthrough.
"""

from __future__ import annotations

import numpy as np

from ._interval import interval
from ._invade import invade
from ._jit import kernel
from ._layout import (
    BREAKTHROUGH,
    F_TIME,
    M_EVENTS,
    M_INLET,
    M_ITERS,
    M_NCAND,
    M_SLOTS,
    NO_FILLING,
    NOT_SPD,
    OK,
)
from ._woodbury import pressure_all, pressure_at


@kernel
def step(net, fac, sol, st, fs, meta, dvec, pressure, want_pressure):  # pragma: no cover
    """One pore-filling event.  Returns (status, pore, dt, inlet_pressure, filling,
    iterations, newly_trapped); the interval's full pressure field goes to
    ``pressure`` when ``want_pressure``."""
    conns, outlets, volume = net.conns, net.outlets, net.volume
    invaded, vol_in, is_open, cand = st.invaded, st.vol_in, st.is_open, st.cand
    g_in, coef, inflow = st.g_in, st.coef, st.inflow
    it0 = meta[M_ITERS]
    status = interval(net, fac, sol, st, fs, meta, dvec)
    iters = meta[M_ITERS] - it0
    if status != OK:
        return status, -1, 0.0, 0.0, 0, iters, 0
    m = meta[M_SLOTS]
    nc = meta[M_NCAND]
    inlet = meta[M_INLET]
    yl = st.yl
    p_inlet = pressure_at(inlet, sol, coef, m, yl)
    nfill = 0
    fill = np.empty(nc, dtype=np.int64)
    for k in range(nc):
        t = cand[k]
        if is_open[t] and dvec[k] > 0.0:
            i = conns[t, 0]
            j = conns[t, 1]
            dst = j if invaded[i] else i
            if inflow[dst] == 0.0:
                fill[nfill] = dst
                nfill += 1
            inflow[dst] += g_in[t] * dvec[k]
    if nfill == 0:
        return NO_FILLING, -1, 0.0, p_inlet, 0, iters, 0
    best = np.int64(-1)  # not the literal -1: that would compile invade() twice
    dt = np.inf
    for f in range(nfill):
        p = fill[f]
        dtp = (volume[p] - vol_in[p]) / inflow[p]
        if dtp < dt:
            dt = dtp
            best = p
    dt = max(dt, 0.0)
    for f in range(nfill):
        p = fill[f]
        vol_in[p] += inflow[p] * dt
        inflow[p] = 0.0
    vol_in[best] = volume[best]
    have_field = want_pressure or outlets[best]
    if have_field:
        pressure_all(net, fac, sol, st, coef, m, pressure, yl)
    fs[F_TIME] += dt
    meta[M_EVENTS] += 1
    ok, n_trapped = invade(best, net, fac, sol, st, fs, meta, m, pressure, have_field)
    if not ok:
        return NOT_SPD, best, dt, p_inlet, nfill, iters, n_trapped
    status = BREAKTHROUGH if outlets[best] else OK
    return status, best, dt, p_inlet, nfill, iters, n_trapped


@kernel
def run(net, fac, sol, st, fs, meta, dvec, pressure, max_events, rec_i, rec_f):  # pragma: no cover
    """Step until breakthrough, a failure or ``max_events``; record each event in
    rec_i[k] = (status, pore, filling, iterations, trapped) and
    rec_f[k] = (dt, time, inlet_pressure, invaded_volume).  Returns the count."""
    vol_in = st.vol_in
    k = 0
    while k < max_events:
        status, pore, dt, p_in, nfill, iters, ntr = step(
            net, fac, sol, st, fs, meta, dvec, pressure, False
        )
        rec_i[k, 0] = status
        rec_i[k, 1] = pore
        rec_i[k, 2] = nfill
        rec_i[k, 3] = iters
        rec_i[k, 4] = ntr
        rec_f[k, 0] = dt
        rec_f[k, 1] = fs[F_TIME]
        rec_f[k, 2] = p_in
        rec_f[k, 3] = vol_in.sum()
        k += 1
        if status != OK:
            break
    return k
