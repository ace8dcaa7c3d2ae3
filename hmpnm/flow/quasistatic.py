"""Quasi-static drainage as a stepper: invasion percolation one pore per event,
honouring radii that mechanics changes between events."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import FlowDidNotConverge
from ..network import Network
from ..physics.pore import entry_pressure
from .stepper import FlowEvent, Stepper

FloatArray = NDArray[np.float64]


class QuasiStaticDrainage(Stepper):
    """Invasion percolation one pore per step, with trapping, as a stepper for coupled
    runs: each step invades through the accessible throat of lowest *current* entry
    pressure, so radii changed by mechanics between steps are honoured.

    The invading cluster is at the entry pressure just overcome, the defending fluid
    at 0 (connected to the outlets), trapped pores at the pressure they were cut off
    with.  There is no time in this mode: events carry the time the injected
    volume would take at ``rate`` (m³/s), for histories.
    """

    def __init__(
        self,
        network: Network,
        *,
        interfacial_tension: float,
        rate: float,
        contact_angle: float = 0.0,
        radius: FloatArray | None = None,
    ) -> None:
        self.network = network
        self.gamma = float(interfacial_tension)
        self.theta = float(contact_angle)
        self.rate = float(rate)
        n = network.n_pores
        self._indptr, self._nbrs, self._thr = network.adjacency
        self.volume = network.pore_volume.astype(float)  # a copy: update_pore_volumes
        self.total_volume = float(self.volume.sum())
        self.invaded = np.zeros(n, dtype=bool)
        self.trapped = np.zeros(n, dtype=bool)
        self.invader_volume = np.zeros(n)
        self.pressure = np.zeros(n)
        self._cand = np.zeros(network.n_throats, dtype=bool)
        self._mark = np.zeros(n, dtype=np.int64)
        self._stamp = 0
        self.events = 0
        self.time = 0.0
        self.total_iterations = 0
        self.done = False
        self.breakthrough = False
        self.update_radii(network.throat_radius if radius is None else radius)
        self._invade(network.inlet)

    def update_radii(self, radius: FloatArray) -> None:
        """New throat radii (m): entry pressures follow."""
        self.radius = np.asarray(radius, dtype=float).copy()
        self.entry = entry_pressure(self.radius, self.gamma, self.theta)

    def _invade(self, pore: int) -> int:
        self.invaded[pore] = True
        self.invader_volume[pore] = self.volume[pore]
        free = []
        for k in range(self._indptr[pore], self._indptr[pore + 1]):
            t, q = int(self._thr[k]), int(self._nbrs[k])
            if self.invaded[q]:
                self._cand[t] = False
            elif not self.trapped[q]:
                self._cand[t] = True
                free.append(q)
        return self._trap_cut_off(free)

    def _trap(self, pores: NDArray[np.int64]) -> int:
        self.trapped[pores] = True
        for p in pores:
            for k in range(self._indptr[p], self._indptr[p + 1]):
                self._cand[self._thr[k]] = False
        return int(pores.size)

    def step(self, want_pressure: bool = True) -> FlowEvent:
        """Invade the next pore."""
        if self.done:
            raise StopIteration("drainage already reached breakthrough")
        cand = np.flatnonzero(self._cand)
        if cand.size == 0:
            raise FlowDidNotConverge("no accessible throat: the invading cluster is sealed")
        t = int(cand[np.argmin(self.entry[cand])])
        a, b = self.network.throat_conns[t]
        pore = int(b if self.invaded[a] else a)
        pc = float(self.entry[t])
        dt = self._settle(self.volume[pore] / self.rate)
        self.time += dt
        self.events += 1
        trapped = self._invade(pore)
        self.pressure = np.where(self.invaded, pc, np.where(self.trapped, self.pressure, 0.0))
        bt = bool(self.network.outlets[pore])
        if bt:
            self.done = self.breakthrough = True
        return FlowEvent(
            index=self.events,
            pore=pore,
            time=self.time,
            dt=dt,
            injected_volume=self.rate * self.time,
            inlet_pressure=pc,
            saturation=float(self.invader_volume.sum() / self.total_volume),
            filling=0,
            iterations=0,
            newly_trapped=trapped,
            breakthrough=bt,
        )
