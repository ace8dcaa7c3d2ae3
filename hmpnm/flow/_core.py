"""Compiled core of the dynamic drainage engine (numba).

The state lives in numpy arrays owned by :class:`hmpnm.flow.DynamicDrainage`,
grouped as four named tuples: :class:`Net` (the network), :class:`Fac` (the
Cholesky factor and its pattern), :class:`Sol` (the Woodbury columns) and
:class:`St` (the drainage state and scratch buffers), with float scalars in
``fs`` (F_* indices) and integers in ``meta`` (M_*).  The kernels take each
tuple as a StructRef of the same arrays (:func:`struct`): one pointer per
argument rather than some 400 scalars, which halved the first-use compile.
The algorithm is that of :class:`hmpnm.testing.ReferenceDrainage` (the slow,
obvious oracle).  Pressure solves use a Cholesky factorization of a base
matrix B and Woodbury updates for the terms (throat dipoles u = e_i − e_j,
pore unit vectors) whose conductance changed since:

    x = y_s + W (r − z),   z = (I + C G_AA)⁻¹ C (U_Aᵀ y_s + G_A: r)

W holds B⁻¹u for every cached term, G = UᵀW, C the changes of the active
terms A, y_s = B⁻¹(injection + trapped-pore terms + capillary terms of the
menisci open in the base), r the capillary terms of the menisci opened or
closed since.  When the column slots run out the current matrix is
refactorized as the new base.

Only the rows of W of the "front" F (the endpoints of every candidate
meniscus and cached term, and the inlet) are kept: the backward solves run
only over the elimination-tree ancestors of F (``in_a``), about a third of
the factor.  A pore joining F gets its row from one such solve (W[q, s] =
u_sᵀ B⁻¹ e_q); the full pressure field, when wanted, is y_s + B⁻¹ U coef.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit, types
from numba.experimental import structref

from ._cholesky import _numeric_left, solve_into
from ._supernodal import numeric_super

Array = np.ndarray


class Net(NamedTuple):
    """The network, read only."""

    conns: Array  # (nt, 2) throat end pores
    ends: Array  # (nt, 2) the same with outlet pores replaced by n (the ground row)
    indptr: Array  # CSR adjacency: pore p's neighbours are nbrs[indptr[p]:indptr[p+1]]
    nbrs: Array
    thr: Array  # the throat to each neighbour
    outlets: Array  # (n,) bool
    volume: Array  # (n,) pore volumes, m³


class Fac(NamedTuple):
    """The fixed-pattern Cholesky factor L of the base matrix (see _cholesky)."""

    lo_p: Array  # lower-triangle pattern of the matrix (CSC) and where each entry goes
    lo_i: Array
    off_slot: Array  # throat t's off-diagonal slot in the lower triangle
    diag_slot: Array  # pore p's diagonal slot
    inner: Array
    parent: Array  # elimination tree
    lp: Array  # L's pattern (CSC) and values
    li: Array
    lx: Array
    perm: Array  # fill-reducing order and its inverse
    iperm: Array
    rp: Array  # row patterns for the left-looking numeric factorization
    rk: Array
    rpos: Array
    scratch: Array
    sn_ptr: Array  # supernodes and their update lists (see _supernodal)
    up_ptr: Array
    up_k: Array
    up_a: Array
    up_b: Array
    relmap: Array  # (n,) scratch of the supernodal factorization
    tmp: Array


class Sol(NamedTuple):
    """Woodbury columns of the cached rank-one terms and the base solution."""

    W: Array  # (n+1, cap) B⁻¹u per slot, valid on the front's rows
    G: Array  # (cap, cap) UᵀW
    ia_e: Array  # slot s's term endpoints (ground row n for a pore term)
    ja_e: Array
    kind_s: Array  # 0 throat dipole, 1 pore ground term
    idx_s: Array  # its throat or pore index
    cdel: Array  # the term's conductance change since the base
    slot_t: Array  # throat t's slot (−1: none)
    slot_p: Array  # pore p's slot (−1: none)
    g_base: Array  # conductances / grounds in the base matrix
    gr_base: Array
    ys: Array  # y_s = B⁻¹ (static right-hand side)


class St(NamedTuple):
    """The drainage state (first rows) and scratch buffers (the rest)."""

    invaded: Array  # (n,) bool
    trapped: Array  # (n,) bool
    vol_in: Array  # (n,) invading volume per pore, m³
    frozen: Array  # (n,) pressure a trapped pore was cut off with, Pa
    ground: Array  # (n,) diagonal ground of trapped pores and the inlet stabilizer
    g_now: Array  # (nt,) current throat conductances
    is_open: Array  # (nt,) bool: meniscus moving
    cand: Array  # candidate menisci, first meta[M_NCAND] entries
    cand_pos: Array  # (nt,) throat's position in cand (−1: none)
    entry: Array  # (nt,) entry pressures, Pa
    g_in: Array  # (nt,) invading-fluid conductances
    g_def: Array  # (nt,) defending-fluid conductances
    coef: Array  # (cap,) Woodbury coefficients of the last solve
    yl: Array  # (n+1,) scratch: pressures
    work: Array  # (n+1,) scratch: triangular solves
    mark: Array  # (n,) BFS stamps
    path: Array  # (n,) elimination-tree path
    col: Array  # (n+1,) scratch column
    inflow: Array  # (n,) filling rates
    queue: Array  # (n,) BFS queue
    base_open: Array  # (nt,) bool: meniscus open in the base right-hand side
    base_sign: Array  # (nt,) its orientation
    base_list: Array  # the base's open menisci
    in_a: Array  # (n,) bool: elimination-tree ancestors of the front
    in_f: Array  # (n,) bool: pore is on the front
    f_list: Array  # the front's pores, first meta[M_NF] entries
    pend: Array  # front pores whose rows of W wait for flush(), first meta[M_NPEND]


# -- the named tuples as compiled structs -----------------------------------------------
# Passed as named tuples, the 60 arrays travel as ~400 scalar arguments into every
# kernel, and each kernel's compilation grew with them (~0.9 s per kernel, most of the
# 50 s first run).  A StructRef travels as one pointer: the kernels take these structs,
# built once per engine from the named tuples (the same arrays, shared).

_I1, _I2 = types.int64[::1], types.int64[:, ::1]
_F1, _F2 = types.float64[::1], types.float64[:, ::1]
_B1 = types.bool_[::1]

#: numba type of every field (the named tuples' arrays are coerced to these).
FIELD_TYPES: dict[type, dict[str, Any]] = {
    Net: dict(conns=_I2, ends=_I2, indptr=_I1, nbrs=_I1, thr=_I1, outlets=_B1, volume=_F1),
    Fac: dict(
        lo_p=_I1, lo_i=_I1, off_slot=_I1, diag_slot=_I1, inner=_I1, parent=_I1, lp=_I1,
        li=_I1, lx=_F1, perm=_I1, iperm=_I1, rp=_I1, rk=_I1, rpos=_I1, scratch=_F1,
        sn_ptr=_I1, up_ptr=_I1, up_k=_I1, up_a=_I1, up_b=_I1, relmap=_I1, tmp=_F1,
    ),
    Sol: dict(
        W=_F2, G=_F2, ia_e=_I1, ja_e=_I1, kind_s=_I1, idx_s=_I1, cdel=_F1, slot_t=_I1,
        slot_p=_I1, g_base=_F1, gr_base=_F1, ys=_F1,
    ),
    St: dict(
        invaded=_B1, trapped=_B1, vol_in=_F1, frozen=_F1, ground=_F1, g_now=_F1,
        is_open=_B1, cand=_I1, cand_pos=_I1, entry=_F1, g_in=_F1, g_def=_F1, coef=_F1,
        yl=_F1, work=_F1, mark=_I1, path=_I1, col=_F1, inflow=_F1, queue=_I1,
        base_open=_B1, base_sign=_F1, base_list=_I1, in_a=_B1, in_f=_B1, f_list=_I1,
        pend=_I1,
    ),
}  # fmt: skip


@structref.register
class StructType(types.StructRef):
    """numba type of one of the structs (Net, Fac, Sol, St)."""

    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(t)) for name, t in fields)


class Struct(structref.StructRefProxy):
    """Python handle of a compiled struct: opaque (read the arrays from the named tuple)."""


structref.define_boxing(StructType, Struct)

_STRUCT_TYPES = {}
for _cls, _fields in FIELD_TYPES.items():
    assert tuple(_fields) == _cls._fields, _cls
    _STRUCT_TYPES[_cls] = StructType(list(_fields.items()))
    globals()[f"_{_cls.__name__}_T"] = _STRUCT_TYPES[_cls]
    # A cached constructor per struct, from its field list (compiled once, like a kernel).
    _src = (
        f"def _make_{_cls.__name__}({', '.join(_fields)}):  # pragma: no cover - compiled\n"
        f"    s = structref.new(_{_cls.__name__}_T)\n"
        + "".join(f"    s.{f} = {f}\n" for f in _fields)
        + "    return s\n"
    )
    exec(compile(_src, __file__, "exec"), globals())
    globals()[f"_make_{_cls.__name__}"] = njit(cache=True)(globals()[f"_make_{_cls.__name__}"])


def _dtype(t) -> tuple[np.dtype, int]:
    return np.dtype(str(t.dtype)), t.ndim


#: The fields the kernels write: the Python side reads them, so they must be shared.
WRITTEN = {Net: (), Fac: ("lx", "scratch", "relmap", "tmp"), Sol: Sol._fields, St: St._fields}


def struct(tup: NamedTuple) -> Struct:
    """The compiled struct of a Net, Fac, Sol or St named tuple, sharing its arrays.

    An array the kernels only read is copied when of another dtype or layout, or
    read only; one they write (:data:`WRITTEN`) must already be of its field type."""
    cls = type(tup)
    args = []
    for name, t in FIELD_TYPES[cls].items():
        dtype, ndim = _dtype(t)
        given = getattr(tup, name)
        a = np.require(given, dtype=dtype, requirements=["C", "W"])
        if a.ndim != ndim or (a is not given and name in WRITTEN[cls]):
            raise ValueError(f"{cls.__name__}.{name}: not a writeable C-contiguous {t}")
        args.append(a)
    return globals()[f"_make_{cls.__name__}"](*args)


# meta (int64) indices
M_SLOTS = 0  # cached columns
M_STATIC_OK = 1  # y_s is up to date
M_FACTORS = 2  # factorizations so far
M_COLUMNS = 3  # columns computed so far
M_NCAND = 4  # candidate menisci
M_ITERS = 5  # active-set iterations so far
M_STAMP = 6  # BFS stamp
M_INLET = 7  # inlet pore
M_MAXIT = 8  # active-set iteration limit
M_EVENTS = 9  # events so far
M_NBASE = 10  # menisci open in the base matrix
M_DONE = 11  # slots whose column is computed (the rest wait for flush())
M_NF = 12  # pores with valid rows of W (the "front")
M_LEFT = 13  # 1: factorize with the left-looking column kernel (the oracle), 0: supernodal
M_NPEND = 14  # front pores whose rows of W are not computed yet (St.pend)
M_LEN = 16

# fs (float64) indices
F_RATE = 0  # Q, m³/s
F_STAB = 1  # inlet stabilizer / trapped-pore ground, m³/(s·Pa)
F_TIME = 2  # s
F_LEN = 4

# Term kinds.  Typed int64 values, not the literals 0 and 1: a literal argument makes
# numba compile a callee once more for each literal value.
THROAT = np.int64(0)
PORE = np.int64(1)

#: Pores the local trapping check of invade() visits before the full searches decide.
LOCAL = np.int64(64)

# step() status codes
OK = 0
BREAKTHROUGH = 1
NO_MENISCUS = 2
NOT_CONVERGED = 3
NOT_SPD = 4
NO_FILLING = 5


@njit(cache=True, inline="always")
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def full_solve(fac, b, n, out, work):  # pragma: no cover - compiled
    """out[:n] = B⁻¹ b in pore order; out[n] = 0."""
    solve_into(fac.lp, fac.li, fac.lx, fac.perm, fac.iperm, b, work, out)
    out[n] = 0.0


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def _add_dipole(b, ends, t, coef, n):  # pragma: no cover - compiled
    if ends[t, 0] < n:
        b[ends[t, 0]] += coef
    if ends[t, 1] < n:
        b[ends[t, 1]] -= coef


@njit(cache=True)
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


@njit(cache=True)
def pressure_at(p, sol, coef, m, ys):  # pragma: no cover - compiled
    W = sol.W
    acc = ys[p]
    for s in range(m):
        acc += W[p, s] * coef[s]
    return acc


@njit(cache=True)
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


@njit(cache=True)
def _meniscus_sign(t, conns, invaded):  # pragma: no cover - compiled
    return 1.0 if invaded[conns[t, 0]] else -1.0


@njit(cache=True)
def _any_open(is_open, cand, nc):  # pragma: no cover - compiled
    for k in range(nc):
        if is_open[cand[k]]:
            return True
    return False


@njit(cache=True)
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


@njit(cache=True)
def _cand_add(t, cand, cand_pos, meta):  # pragma: no cover - compiled
    if cand_pos[t] >= 0:
        return
    k = meta[M_NCAND]
    cand[k] = t
    cand_pos[t] = k
    meta[M_NCAND] = k + 1


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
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


class AheadOfTime(NamedTuple):
    """Who compiles what before a coupled run's first event (hmpnm.jobs.precompile)."""

    child_first: list  # (kernel, signature): another process compiles these first,
    here: list  # this process compiles these meanwhile (ordered as step reaches them),
    after: tuple  # then, once the child has cached this callee of theirs,
    late: list  # these, which step reaches last; then the child compiles
    child_last: list  # these, which call all the above (step: the whole coupled event)


def ahead_of_time() -> AheadOfTime:
    """The kernels a coupled run calls, with the signatures it calls them with, split
    between two processes that compile them into the cache at once (see
    :class:`AheadOfTime`).  A test checks that a run compiles exactly these."""
    net, fac, sol, st = (_STRUCT_TYPES[c] for c in (Net, Fac, Sol, St))
    i8, b = types.int64, types.boolean
    return AheadOfTime(
        child_first=[(interval, (net, fac, sol, st, _F1, _I1, _F1))],
        here=[
            (static_solve, (net, fac, sol, st, _F1, _I1)),
            (_dense_solve, (_F2, _F1)),
            (pressure_at, (i8, sol, _F1, i8, _F1)),
            (pressure_all, (net, fac, sol, st, _F1, i8, _F1, _F1)),
            (_cand_remove, (i8, _I1, _I1, _I1)),
            (_cand_add, (i8, _I1, _I1, _I1)),
        ],
        after=(set_term, (i8, i8, net, fac, sol, st, _F1, _I1)),
        late=[(invade, (i8, net, fac, sol, st, _F1, _I1, i8, _F1, b))],
        child_last=[(step, (net, fac, sol, st, _F1, _I1, _F1, _F1, b))],
    )
