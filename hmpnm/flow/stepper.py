"""What the drainage steppers share: the event they return and their views."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import _kernels as kern

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FlowEvent:
    """One pore-filling event of the dynamic engine."""

    index: int
    """Events so far (1 for the first filled pore)."""
    pore: int
    """The pore that became full of invading fluid."""
    time: float
    """Time since injection started, s."""
    dt: float
    """Time since the previous event, s."""
    injected_volume: float
    """Q·t, m³."""
    inlet_pressure: float
    """Pressure of the inlet pore during the interval that ended here, Pa."""
    saturation: float
    """Invading-fluid volume over total pore volume (inlet pore included)."""
    filling: int
    """Pores that were filling during the interval."""
    iterations: int
    """Active-set iterations of the interval's pressure solve."""
    newly_trapped: int
    """Pores trapped by this event."""
    breakthrough: bool
    """The filled pore is an outlet: the invading fluid has percolated."""


@dataclass(frozen=True, kw_only=True, eq=False)
class DrainageState:
    """What a drainage run carries from one network to the next (issue 22): the
    state a stepper continues from, per pore and throat of its network, SI."""

    invaded: NDArray[np.bool_]
    """(Np,) pores full of invading fluid (the inlet's cluster)."""
    trapped: NDArray[np.bool_]
    """(Np,) defending pores cut off from every outlet."""
    invader_volume: FloatArray
    """(Np,) invading fluid per pore, m³ (the pore volume where invaded)."""
    frozen: FloatArray
    """(Np,) the pressure each trapped pore keeps, Pa."""
    pressure: FloatArray
    """(Np,) the last pressure field, Pa (trapped pores: their frozen pressure)."""
    candidates: NDArray[np.int64]
    """The meniscus throats (invaded to free defending pore), in the engine's order."""
    is_open: NDArray[np.bool_]
    """(Nt,) menisci that moved in the last interval (the active set's first guess)."""
    time: float
    """s since injection started."""
    events: int
    """Filling events so far."""
    storage_owed: float = 0.0
    """:attr:`Stepper.storage_owed`, m³."""


class Stepper:
    """Views shared by the drainage steppers (they keep invader_volume, volume,
    invaded, trapped, rate and network; the Python ones also the adjacency _indptr,
    _nbrs, _mark, _stamp and a ``_trap(pores)`` method)."""

    _owed = 0.0
    """Invading fluid placed in pores by volume changes and not yet paid by the
    injection, m³ (negative: fluid expelled into the front, not yet placed)."""

    def update_pore_volumes(self, volume: FloatArray) -> None:
        """New pore volumes (m³) between steps, as the grains move.

        Invaded pores stay full: the invading fluid they gain (lose) is drawn from
        (returned to) the injection.  A partly filled pore keeps its invading
        volume — the defending fluid is what is displaced — unless the pore
        shrinks below it: it is then full and the excess is returned.  The
        balance is settled in time: the next events take the owed volume's
        Q-time longer (shorter, not below 0), so Q·t stays the invaded volume
        less the inlet pore's initial volume, less :attr:`storage_owed`, which is
        non-zero only while a returned surplus exceeds a whole event's filling.
        Pressures are unchanged: the staggered step lumps the storage flux."""
        v = np.asarray(volume, dtype=float)
        if v.shape != self.volume.shape or not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ValueError(f"pore volumes: expected {self.volume.shape} finite values > 0 m³")
        inv = self.invader_volume
        old = inv.copy()
        self.volume[:] = v  # in place: the compiled core reads this array
        np.minimum(inv, v, out=inv)
        inv[self.invaded] = v[self.invaded]
        self._owed += float(np.sum(inv - old))
        self.total_volume = float(v.sum())

    @property
    def storage_owed(self) -> float:
        """Invader volume placed by pore-volume changes and not yet injected, m³."""
        return self._owed

    def _settle(self, dt: float) -> float:
        """The time step of an event whose front filled for ``dt`` (s) at rate Q,
        with the owed storage paid: dt + owed/Q, or 0 if a surplus exceeds it
        (the rest carries on to the next event)."""
        if self._owed == 0.0:
            return dt
        step = dt + self._owed / self.rate
        if step >= 0.0:
            self._owed = 0.0
            return step
        self._owed = step * self.rate
        return 0.0

    def run(self, max_events: int | None = None) -> list[FlowEvent]:
        """Step until breakthrough (or ``max_events``); return the events."""
        out = []
        while not self.done and (max_events is None or len(out) < max_events):
            out.append(self.step())
        return out

    @property
    def saturation(self) -> FloatArray:
        """Invading-fluid saturation of each pore."""
        return self.invader_volume / self.volume

    @property
    def invaded_volume(self) -> float:
        return float(self.invader_volume.sum())

    def _trap_cut_off(self, free: list[int]) -> int:
        """Trap (``self._trap``) every defending cluster next to the just-invaded pore
        (``free``: its defending neighbours) that no longer reaches an outlet;
        returns the number of pores trapped.  One neighbour alone cannot be cut off."""
        trapped = 0
        if len(free) < 2:
            return trapped
        blocked = self.invaded | self.trapped
        for q in free:
            if self.trapped[q]:  # trapped with an earlier neighbour's cluster
                continue
            self._stamp += 1
            reached, visited = kern.search_cluster(
                q, blocked, self.network.outlets, self._indptr, self._nbrs, self._mark, self._stamp
            )
            if not reached:
                trapped += self._trap(visited)
        return trapped

    def pore_status(self) -> NDArray[np.int8]:
        """0 defending, 1 filling, 2 invaded, 3 trapped (defending or partly filled)."""
        s = np.zeros(self.network.n_pores, dtype=np.int8)
        s[(self.invader_volume > 0) & ~self.invaded] = 1
        s[self.invaded] = 2
        s[self.trapped] = 3
        return s
