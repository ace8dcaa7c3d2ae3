"""What the coupling loop returns: its per-event history, saved steps and totals."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..network import Network

FloatArray = NDArray[np.float64]


@dataclass
class Snapshot:
    """The state after one event, for the VTK series and figures."""

    event: int
    time: float
    pressure: FloatArray
    saturation: FloatArray
    status: NDArray[np.int8]
    positions: FloatArray
    throat_radius: FloatArray
    network: Network | None = None
    """The network the fields are on (a rebuild changes it mid-run)."""
    rebuild_count: int = 0
    """How many rebuilds the run had made when this step was saved."""


@dataclass
class CoupledOutcome:
    """What the loop returns: per-event history rows and the run's totals."""

    history: list[dict[str, Any]]
    snapshots: list[Snapshot]
    final: Snapshot
    initial_positions: FloatArray
    coupling_steps: int = 0
    mechanics_iterations: int = 0
    saddles_left: int = 0
    """Saddle equilibria the mechanics reached and left (contact's ``leave_saddles``)."""
    stalls_settled: int = 0
    """Stalled relaxations contact's active-set Newton or damped dynamics took to an
    equilibrium."""
    dynamics_settled: int = 0
    """Solves contact's damped dynamics took to an equilibrium (off the square
    lattice where Newton failed at a small load step; after a stalled relaxation)."""
    flow_iterations: int = 0
    flow_s: float = 0.0
    mechanics_s: float = 0.0
    max_displacement: float = 0.0
    max_overlap: float = 0.0
    fractured: bool = False
    rearranged: bool = False
    rearranged_at: list[dict[str, Any]] = field(default_factory=list)
    unstable: bool = False
    """Some mechanics solve ended on an equilibrium that is not stable (backend
    "contact": a tangent stiffness that is not positive definite)."""
    unstable_at: list[dict[str, Any]] = field(default_factory=list)
    limit_steps: list[int] = field(default_factory=list)
    """Events whose mechanics solve stopped at a limit point (``converged`` False with
    ``unstable``): the state kept is the last equilibrium, short of the full load."""
    mechanics_stopped_at: int | None = None
    """The event after which the grains stayed where they were, because the pack had
    lost stability or left the model's validity (None: the mechanics ran to the end)."""
    mechanics_stopped_reason: str | None = None
    """Why the mechanics stopped at :attr:`mechanics_stopped_at`."""
    flowing_solves: int = 0
    """Mechanics solves made after a solve whose grains kept moving, under the
    pressures the flow gave on the moved grains within the same event (a network
    that follows the grains)."""
    motion_checks: int = 0
    """With a motion tolerance: the predictions of the grains' motion made (each one
    solve on the last mechanics solve's tangent)."""
    coarse_steps: list[dict[str, Any]] = field(default_factory=list)
    final_every: int = 1
    breakthrough: bool = False
    stop_reason: str = ""
    invasion_event: NDArray[np.int64] | None = None
    peak_pressure: FloatArray | None = None
    """Every pore's largest pressure over all events, Pa (with track_peak_pressure)."""
    pore_volume: FloatArray | None = None
    """The pore volumes at the end, m³ (the initial ones unless moving_volumes)."""
    max_volume_change: float = 0.0
    """The largest |V/V0 − 1| of any pore over the run (moving_volumes)."""
    rebuilds: list[dict[str, Any]] = field(default_factory=list)
    """With a :class:`RebuildPolicy`: each rebuild's event, reason, pores and throats."""
    network: Network | None = None
    """With a :class:`RebuildPolicy`: the network at the end (the snapshots before a
    rebuild are on the network of their time); None without one."""
