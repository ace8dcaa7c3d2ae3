"""Woodbury columns and solves of the dynamic drainage engine's compiled core.

Pressure solves use a Cholesky factorization of a base matrix B (:mod:`._factor`)
and Woodbury updates for the terms (throat dipoles u = e_i − e_j, pore unit
vectors) whose conductance changed since:

    x = y_s + W (r − z),   z = (I + C G_AA)⁻¹ C (U_Aᵀ y_s + G_A: r)

W holds B⁻¹u for every cached term, G = UᵀW, C the changes of the active
terms A, y_s = B⁻¹(injection + trapped-pore terms + capillary terms of the
menisci open in the base), r the capillary terms of the menisci opened or
closed since (:mod:`._interval`).

Only the rows of W of the "front" F (the endpoints of every candidate
meniscus and cached term, and the inlet) are kept: the backward solves run
only over the elimination-tree ancestors of F (``in_a``), about a third of
the factor.  A pore joining F gets its row from one such solve (W[q, s] =
u_sᵀ B⁻¹ e_q); the full pressure field, when wanted, is y_s + B⁻¹ U coef.
"""

from __future__ import annotations

import numpy as np

from ._cholesky import solve_into
from ._jit import kernel
from ._layout import (
    F_RATE,
    M_COLUMNS,
    M_DONE,
    M_INLET,
    M_NBASE,
    M_NF,
    M_NPEND,
    M_SLOTS,
    M_STATIC_OK,
)


@kernel(inline="always")
def _merge_paths(path, length):  # pragma: no cover - compiled
    """The sorted union of the two rising runs in path[:length] (a's path, then b's)."""
    na = 1
    while na < length and path[na] > path[na - 1]:
        na += 1
    out = np.empty(length, dtype=np.int64)
    i, j, k = 0, na, 0
    while i < na or j < length:
        if j >= length or (i < na and path[i] < path[j]):
            v = path[i]
            i += 1
        elif i >= na or path[j] < path[i]:
            v = path[j]
            j += 1
        else:
            v = path[i]
            i += 1
            j += 1
        if k == 0 or out[k - 1] != v:
            out[k] = v
            k += 1
    return out[:k]


@kernel
def _dense_solve(a, b):  # pragma: no cover - compiled
    """x = a⁻¹ b by Gaussian elimination with partial pivoting (a, b overwritten).

    Used instead of np.linalg.solve, whose compiled error paths alone take
    seconds to compile."""
    n = b.size
    for k in range(n):
        piv = k
        big = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > big:
                big = abs(a[i, k])
                piv = i
        if piv != k:
            for j in range(n):
                a[k, j], a[piv, j] = a[piv, j], a[k, j]
            b[k], b[piv] = b[piv], b[k]
        d = a[k, k]
        for i in range(k + 1, n):
            f = a[i, k] / d
            if f != 0.0:
                a[i, k] = f
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
                b[i] -= f * b[k]
    for k in range(n - 1, -1, -1):
        acc = b[k]
        for j in range(k + 1, n):
            acc -= a[k, j] * b[j]
        b[k] = acc / a[k, k]
    return b


@kernel
def column(fac, a, b, n, work, path, in_a):  # pragma: no cover - compiled
    """work (permuted order) = B⁻¹(e_a − e_b) on the nodes of ``in_a`` (an index
    ≥ n drops its term); a and b must lie in the front.

    The forward solve runs over the elimination-tree paths of a and b, the
    backward solve over the ancestor closure ``in_a`` only."""
    lp, li, lx, parent, iperm = fac.lp, fac.li, fac.lx, fac.parent, fac.iperm
    for k in range(n):
        work[k] = 0.0
    length = 0
    for end in range(2):
        node = a if end == 0 else b
        if node >= n:
            continue
        q = iperm[node]
        work[q] += 1.0 if end == 0 else -1.0
        while q != -1:
            path[length] = q
            length += 1
            q = parent[q]
    # Both paths rise (a parent's index exceeds its child's) and share their top
    # from the common ancestor on: merge them into one rising list.
    nodes = _merge_paths(path, length)
    for t in range(nodes.size):
        j = nodes[t]
        yj = work[j] / lx[lp[j]]
        work[j] = yj
        if yj != 0.0:
            for p in range(lp[j] + 1, lp[j + 1]):
                work[li[p]] -= lx[p] * yj
    for j in range(n - 1, -1, -1):
        if not in_a[j]:
            continue
        acc = work[j]
        for p in range(lp[j] + 1, lp[j + 1]):
            acc -= lx[p] * work[li[p]]
        work[j] = acc / lx[lp[j]]


@kernel
def ensure_front(q, net, fac, sol, st, meta):  # pragma: no cover - compiled
    """Make pore q (< n) part of the front: mark its ancestors and give it its row
    of W for every computed column."""
    in_a, in_f, f_list, work, path = st.in_a, st.in_f, st.f_list, st.work, st.path
    n = net.outlets.size
    if q >= n or in_f[q]:
        return
    parent, iperm = fac.parent, fac.iperm
    in_f[q] = True
    f_list[meta[M_NF]] = q
    meta[M_NF] += 1
    j = iperm[q]
    while j != -1 and not in_a[j]:
        in_a[j] = True
        j = parent[j]
    done = meta[M_DONE]
    if done == 0:
        return
    W, ia_e, ja_e = sol.W, sol.ia_e, sol.ja_e
    column(fac, q, n, n, work, path, in_a)
    meta[M_COLUMNS] += 1
    for s in range(done):
        a = ia_e[s]
        b = ja_e[s]
        v = work[iperm[a]] if a < n else 0.0
        if b < n:
            v -= work[iperm[b]]
        W[q, s] = v


@kernel
def front_later(q, net, fac, st, meta):  # pragma: no cover - compiled
    """As :func:`ensure_front`, but pore q's rows of W wait for the next
    :func:`flush` (none are needed if the matrix is refactorized first)."""
    in_a, in_f = st.in_a, st.in_f
    if q >= net.outlets.size or in_f[q]:
        return
    in_f[q] = True
    st.f_list[meta[M_NF]] = q
    meta[M_NF] += 1
    j = fac.iperm[q]
    while j != -1 and not in_a[j]:
        in_a[j] = True
        j = fac.parent[j]
    if meta[M_DONE] > 0:
        st.pend[meta[M_NPEND]] = q
        meta[M_NPEND] += 1


@kernel
def full_solve(fac, b, n, out, work):  # pragma: no cover - compiled
    """out[:n] = B⁻¹ b in pore order; out[n] = 0."""
    solve_into(fac.lp, fac.li, fac.lx, fac.perm, fac.iperm, b, work, out)
    out[n] = 0.0


@kernel
def add_slot(kind, idx, net, fac, sol, st, meta):  # pragma: no cover - compiled
    """Give a term (kind 0: throat idx, 1: pore idx) a slot; its column is computed
    by the next :func:`flush`.  Returns the slot, or −1 when every slot is taken."""
    ends, outlets = net.ends, net.outlets
    W, ia_e, ja_e, kind_s, idx_s = sol.W, sol.ia_e, sol.ja_e, sol.kind_s, sol.idx_s
    slot_t, slot_p = sol.slot_t, sol.slot_p
    n = outlets.size
    m = meta[M_SLOTS]
    if m >= W.shape[1]:
        return -1
    if kind == 0:
        slot_t[idx] = m
        ia_e[m] = ends[idx, 0]
        ja_e[m] = ends[idx, 1]
    else:
        slot_p[idx] = m
        ia_e[m] = n if outlets[idx] else idx
        ja_e[m] = n
    kind_s[m] = kind
    idx_s[m] = idx
    sol.cdel[m] = 0.0
    meta[M_SLOTS] = m + 1
    ensure_front(ia_e[m], net, fac, sol, st, meta)
    ensure_front(ja_e[m], net, fac, sol, st, meta)
    return m


@kernel
def flush(net, fac, sol, st, meta):  # pragma: no cover - compiled
    """Compute the front rows of the columns B⁻¹u of every slot added since the last
    flush, and their rows and columns of G."""
    W, G, ia_e, ja_e = sol.W, sol.G, sol.ia_e, sol.ja_e
    work, path = st.work, st.path
    in_a, f_list = st.in_a, st.f_list
    iperm = fac.iperm
    n = net.outlets.size
    m0 = meta[M_DONE]
    m = meta[M_SLOTS]
    for h in range(meta[M_NPEND]):  # rows of the columns computed before q joined
        q = st.pend[h]
        column(fac, q, n, n, work, path, in_a)
        meta[M_COLUMNS] += 1
        for s in range(m0):
            v = work[iperm[ia_e[s]]] if ia_e[s] < n else 0.0
            if ja_e[s] < n:
                v -= work[iperm[ja_e[s]]]
            W[q, s] = v
    meta[M_NPEND] = 0
    if m <= m0:
        return
    nf = meta[M_NF]
    for c in range(m0, m):
        column(fac, ia_e[c], ja_e[c], n, work, path, in_a)
        for f in range(nf):
            q = f_list[f]
            W[q, c] = work[iperm[q]]
        W[n, c] = 0.0
    for c in range(m0, m):
        for s in range(m):
            v = W[ia_e[s], c] - W[ja_e[s], c]
            G[s, c] = v
            G[c, s] = v
    meta[M_DONE] = m
    meta[M_COLUMNS] += m - m0


@kernel
def _add_dipole(b, ends, t, coef, n):  # pragma: no cover - compiled
    if ends[t, 0] < n:
        b[ends[t, 0]] += coef
    if ends[t, 1] < n:
        b[ends[t, 1]] -= coef


@kernel
def static_solve(net, fac, sol, st, fs, meta):  # pragma: no cover - compiled
    """y_s = B⁻¹(Q e_inlet + Σ_trapped ground·frozen e_k + base-open capillary terms)."""
    ends, outlets = net.ends, net.outlets
    trapped, frozen, ground, work = st.trapped, st.frozen, st.ground, st.work
    entry, g_in, base_sign, base_list = st.entry, st.g_in, st.base_sign, st.base_list
    n = outlets.size
    b = np.zeros(n)
    b[meta[M_INLET]] = fs[F_RATE]
    for k in range(n):
        if trapped[k] and not outlets[k]:
            b[k] += ground[k] * frozen[k]
    for i in range(meta[M_NBASE]):
        t = base_list[i]
        _add_dipole(b, ends, t, base_sign[t] * g_in[t] * entry[t], n)
    full_solve(fac, b, n, sol.ys, work)
    meta[M_STATIC_OK] = 1


@kernel
def pressure_at(p, sol, coef, m, ys):  # pragma: no cover - compiled
    W = sol.W
    acc = ys[p]
    for s in range(m):
        acc += W[p, s] * coef[s]
    return acc


@kernel
def pressure_all(net, fac, sol, st, coef, m, out, ys):  # pragma: no cover - compiled
    """out[:n] = ys + B⁻¹ Σ_s coef_s u_s: the whole field of the current solution."""
    ia_e, ja_e = sol.ia_e, sol.ja_e
    n = net.outlets.size
    b = np.zeros(n)
    for s in range(m):
        if ia_e[s] < n:
            b[ia_e[s]] += coef[s]
        if ja_e[s] < n:
            b[ja_e[s]] -= coef[s]
    full = np.zeros(n + 1)
    full_solve(fac, b, n, full, st.work)
    for p in range(n):
        out[p] = ys[p] + full[p]


@kernel
def _meniscus_sign(t, conns, invaded):  # pragma: no cover - compiled
    return 1.0 if invaded[conns[t, 0]] else -1.0
