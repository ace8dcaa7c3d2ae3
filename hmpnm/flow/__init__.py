"""Flow on the pore network (MODEL.md §2–4): steady single-phase solves, invasion
percolation, and the dynamic and quasi-static drainage steppers coupled runs use.

The names load on first access, so that importing one submodule (the compiled
core, in the process that compiles it ahead of a first run) imports no other."""

from __future__ import annotations

from importlib import import_module
from typing import Any

# Public name -> submodule that defines it.
_LAZY = {
    "RESOLVABLE_DROP": "dynamic",
    "DynamicDrainage": "dynamic",
    "InvasionResult": "invasion",
    "invasion_percolation": "invasion",
    "QuasiStaticDrainage": "quasistatic",
    "SinglePhase": "steady",
    "permeability": "steady",
    "single_phase": "steady",
    "throat_conductance": "steady",
    "transfer_state": "transfer",
    "DrainageState": "stepper",
    "FlowEvent": "stepper",
    "Stepper": "stepper",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
