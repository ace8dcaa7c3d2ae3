"""State layout of the dynamic drainage engine's compiled core (numba).

The state lives in numpy arrays owned by :class:`hmpnm.flow.DynamicDrainage`,
grouped as four named tuples: :class:`Net` (the network), :class:`Fac` (the
Cholesky factor and its pattern), :class:`Sol` (the Woodbury columns) and
:class:`St` (the drainage state and scratch buffers), with float scalars in
``fs`` (F_* indices) and integers in ``meta`` (M_*), which the Python side reads
and writes by name through :class:`Meta` and :class:`Scalars`.  The kernels take
each tuple as a StructRef of the same arrays (:func:`struct`): one pointer per
argument rather than some 400 scalars, which halved the first-use compile.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import types
from numba.experimental import structref

from ._jit import kernel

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
    globals()[f"_make_{_cls.__name__}"] = kernel(globals()[f"_make_{_cls.__name__}"])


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


class Structs(NamedTuple):
    """The compiled structs of one engine's Net, Fac, Sol and St (:func:`struct`)."""

    net: Struct
    fac: Struct
    sol: Struct
    st: Struct

    @classmethod
    def of(cls, net: Net, fac: Fac, sol: Sol, st: St) -> Structs:
        return cls(struct(net), struct(fac), struct(sol), struct(st))


def _slot(index: int, cast: type, doc: str) -> property:
    def get(self) -> Any:
        return cast(self.array[index])

    def put(self, value: Any) -> None:
        self.array[index] = value

    return property(get, put, doc=doc)


class Meta:
    """The kernels' integer slots ``meta`` (an int64 array, :attr:`array`) by name."""

    __slots__ = ("array",)

    def __init__(self) -> None:
        self.array = np.zeros(M_LEN, dtype=np.int64)

    slots = _slot(M_SLOTS, int, "cached columns")
    static_ok = _slot(M_STATIC_OK, int, "1: y_s is up to date")
    factorizations = _slot(M_FACTORS, int, "factorizations so far")
    columns = _slot(M_COLUMNS, int, "columns computed so far")
    n_cand = _slot(M_NCAND, int, "candidate menisci")
    iterations = _slot(M_ITERS, int, "active-set iterations so far")
    inlet = _slot(M_INLET, int, "inlet pore")
    max_iterations = _slot(M_MAXIT, int, "active-set iteration limit")
    events = _slot(M_EVENTS, int, "events so far")
    left_looking = _slot(M_LEFT, int, "1: factorize with the left-looking kernel")


class Scalars:
    """The kernels' float slots ``fs`` (a float64 array, :attr:`array`) by name."""

    __slots__ = ("array",)

    def __init__(self) -> None:
        self.array = np.zeros(F_LEN)

    rate = _slot(F_RATE, float, "injection rate Q, m³/s")
    stabilizer = _slot(F_STAB, float, "inlet stabilizer / trapped-pore ground, m³/(s·Pa)")
    time = _slot(F_TIME, float, "time, s")
