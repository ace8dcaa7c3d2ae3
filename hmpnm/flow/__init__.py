"""Flow on the pore network (MODEL.md §2–4): steady single-phase solves, invasion
percolation, and the dynamic and quasi-static drainage steppers coupled runs use."""

from __future__ import annotations

from .dynamic import RESOLVABLE_DROP, DynamicDrainage
from .invasion import InvasionResult, invasion_percolation
from .quasistatic import QuasiStaticDrainage
from .steady import SinglePhase, permeability, single_phase, throat_conductance
from .stepper import FlowEvent, Stepper

__all__ = [
    "RESOLVABLE_DROP",
    "DynamicDrainage",
    "FlowEvent",
    "InvasionResult",
    "QuasiStaticDrainage",
    "SinglePhase",
    "Stepper",
    "invasion_percolation",
    "permeability",
    "single_phase",
    "throat_conductance",
]
