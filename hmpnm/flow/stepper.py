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


class Stepper:
    """Views shared by the drainage steppers (they keep invader_volume, volume,
    invaded, trapped and network; the Python ones also the adjacency _indptr,
    _nbrs, _mark, _stamp and a ``_trap(pores)`` method)."""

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
