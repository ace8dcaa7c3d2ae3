"""Compiled core of the dynamic drainage engine (numba): its entry points by name,
and the plan of who compiles what ahead of a coupled run's first event.

The algorithm is that of :class:`hmpnm.testing.ReferenceDrainage` (the slow,
obvious oracle), in these files, each importing only those above it:

- :mod:`._layout`: the state (named tuples of arrays, their compiled structs, the
  integer and float slots ``meta`` and ``fs``, status codes);
- :mod:`._woodbury`: Woodbury columns on the front and the pressure solves;
- :mod:`._factor`: the base matrix's factorization and the changed terms;
- :mod:`._interval`: the active-set solve of one interval;
- :mod:`._invade`: the candidate menisci and trapping as a pore is invaded;
- :mod:`._step`: one event, and the compiled loop of events.

:class:`Core` is the Python side's handle: it calls the kernels with one engine's
state and returns their results as named fields.  The kernels' on-disk cache is
stale when any of these files changes (:mod:`._jit`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import types

from ._factor import factor, set_term
from ._interval import interval
from ._invade import _cand_add, _cand_remove, invade
from ._layout import (
    _F1,
    _F2,
    _I1,
    _STRUCT_TYPES,
    BREAKTHROUGH,
    M_SLOTS,
    NO_FILLING,
    NO_MENISCUS,
    NOT_CONVERGED,
    NOT_SPD,
    OK,
    Fac,
    Meta,
    Net,
    Scalars,
    Sol,
    St,
    Structs,
)
from ._step import run, step
from ._woodbury import _dense_solve, pressure_all, pressure_at, static_solve

__all__ = [
    "BREAKTHROUGH",
    "NOT_CONVERGED",
    "NOT_SPD",
    "NO_FILLING",
    "NO_MENISCUS",
    "OK",
    "AheadOfTime",
    "Core",
    "Events",
    "Fac",
    "Meta",
    "Net",
    "Scalars",
    "Sol",
    "St",
    "StepResult",
    "ahead_of_time",
]  # fmt: skip


class StepResult(NamedTuple):
    """One event as the compiled step returns it (SI)."""

    status: int  # OK, BREAKTHROUGH or a failure code
    pore: int  # the pore filled (−1 on failure)
    dt: float  # s
    inlet_pressure: float  # Pa, the interval's
    filling: int  # pores filling during the interval
    iterations: int  # active-set iterations
    newly_trapped: int


class Events(NamedTuple):
    """The compiled loop's record, one entry per event (views of its buffers)."""

    status: np.ndarray
    pore: np.ndarray
    filling: np.ndarray
    iterations: np.ndarray
    newly_trapped: np.ndarray
    dt: np.ndarray  # s
    time: np.ndarray  # s, after the event
    inlet_pressure: np.ndarray  # Pa
    invaded_volume: np.ndarray  # m³, after the event


class Core:
    """The compiled kernels over one engine's state (the arrays of ``net``, ``fac``,
    ``sol`` and ``st``, shared; ``meta`` and ``scalars`` are read and written by name)."""

    def __init__(self, net: Net, fac: Fac, sol: Sol, st: St, meta: Meta, fs: Scalars) -> None:
        self.structs = Structs.of(net, fac, sol, st)
        self.st, self.meta, self.fs = st, meta, fs

    def factor(self) -> bool:
        """Factorize the current matrix as the new base; False if not SPD."""
        k = self.structs
        return bool(factor(k.net, k.fac, k.sol, k.st, self.fs.array, self.meta.array))

    def add_candidate(self, throat: int) -> None:
        """Make ``throat`` a candidate meniscus (no-op if it is one)."""
        _cand_add(throat, self.st.cand, self.st.cand_pos, self.meta.array)

    def step(self, dvec: np.ndarray, pressure: np.ndarray, want_pressure: bool) -> StepResult:
        """One event; the interval's field goes to ``pressure`` when ``want_pressure``."""
        k = self.structs
        return StepResult(
            *step(
                k.net, k.fac, k.sol, k.st, self.fs.array, self.meta.array, dvec, pressure,
                want_pressure,
            )
        )  # fmt: skip

    def pressure_now(self, dvec: np.ndarray, pressure: np.ndarray) -> int:
        """The current interval's field into ``pressure`` (Pa), no pore filled (after
        new radii); returns the active-set solve's status."""
        k = self.structs
        meta = self.meta.array
        status = int(interval(k.net, k.fac, k.sol, k.st, self.fs.array, meta, dvec))
        if status == OK:
            slots = int(meta[M_SLOTS])
            pressure_all(k.net, k.fac, k.sol, k.st, self.st.coef, slots, pressure, self.st.yl)
        return status

    def run(self, dvec: np.ndarray, pressure: np.ndarray, max_events: int) -> Events:
        """Step until breakthrough, a failure or ``max_events`` (compiled loop)."""
        k = self.structs
        rec_i = np.zeros((max_events, 5), dtype=np.int64)
        rec_f = np.zeros((max_events, 4))
        n = run(
            k.net, k.fac, k.sol, k.st, self.fs.array, self.meta.array, dvec, pressure,
            max_events, rec_i, rec_f,
        )  # fmt: skip
        i, f = rec_i[:n], rec_f[:n]
        return Events(
            i[:, 0], i[:, 1], i[:, 2], i[:, 3], i[:, 4], f[:, 0], f[:, 1], f[:, 2], f[:, 3]
        )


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
