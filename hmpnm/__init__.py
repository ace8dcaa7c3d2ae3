"""hmpnm: flow-driven deformation of granular porous media.

A pore-network model of two-phase drainage at constant rate, coupled two-way
to a Hertzian grain pack whose mechanics runs on a chosen backend (the fast
block-spring solver, or YADE / LIGGGHTS).  Importing hmpnm has no side
effects; the heavy pieces load on first use.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from ._version import __version__

# Public name -> module that defines it (loaded on first access).
_LAZY = {
    **dict.fromkeys(
        ["Case", "Fluids", "Injection", "Grains", "NetworkSpec", "RunSettings", "DemSettings"],
        "hmpnm.case",
    ),
    "load_case": "hmpnm.case",
    "paper": "hmpnm.case",
    "run": "hmpnm.jobs.run",
    "RunResult": "hmpnm.jobs.run",
    "compare": "hmpnm.jobs.compare",
    "render": "hmpnm.jobs.render",
    "sweep": "hmpnm.jobs.sweep",
    **dict.fromkeys(
        [
            "HmpnmError",
            "CaseError",
            "FlowDidNotConverge",
            "MechanicsDidNotConverge",
            "BackendError",
            "BackendUnavailable",
        ],
        "hmpnm.errors",
    ),
}
#: Public submodules reachable as attributes.
_MODULES = {"dimensionless": "hmpnm.physics.dimensionless"}

__all__ = ["__version__", *_LAZY, *_MODULES]


def __getattr__(name: str) -> Any:
    if name in _MODULES:
        value = import_module(_MODULES[name])
    elif name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
    else:
        raise AttributeError(f"module 'hmpnm' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
