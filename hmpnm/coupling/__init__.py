"""The staggered two-way coupling loop (MODEL.md §6).

flow event(s) → pore pressures → fluid forces → backend → grain positions →
throat radii (entry pressure, conductance) and, with ``moving_volumes``, pore
volumes → next event.  The loop knows the
:class:`~hmpnm.backends.base.Backend` protocol only, never which backend it
drives.  Files: ``policy`` (when to couple, whether the network follows the
grains), ``rules`` (the geometry that follows the grains), ``loop`` (the loop and
its steps), ``outcome`` (what it returns).
"""

from .loop import couple
from .outcome import CoupledOutcome, Snapshot
from .policy import CouplingPolicy, RebuildPolicy
from .rules import MIN_RADIUS_FRACTION

__all__ = [
    "MIN_RADIUS_FRACTION",
    "CoupledOutcome",
    "CouplingPolicy",
    "RebuildPolicy",
    "Snapshot",
    "couple",
]
