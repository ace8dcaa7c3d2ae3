"""hmpnm: flow-driven deformation of granular porous media.

A pore-network model of two-phase drainage at constant rate, coupled two-way
to a Hertzian grain pack whose mechanics runs on a chosen backend (the fast
block-spring solver, or YADE / LIGGGHTS).  Importing hmpnm has no side
effects; the heavy pieces load on first use.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

# Public name -> module that defines it (loaded on first access).
_LAZY = {
    "Case": "hmpnm.case",
    "Fluids": "hmpnm.case",
    "Injection": "hmpnm.case",
    "Grains": "hmpnm.case",
    "NetworkSpec": "hmpnm.case",
    "RunSettings": "hmpnm.case",
    "DemSettings": "hmpnm.case",
    "load_case": "hmpnm.case",
    "run": "hmpnm.api",
    "RunResult": "hmpnm.api",
    "cases": "hmpnm.cases",
    "dimensionless": "hmpnm.dimensionless",
    "CaseError": "hmpnm.errors",
    "HmpnmError": "hmpnm.errors",
    "FlowDidNotConverge": "hmpnm.errors",
    "MechanicsDidNotConverge": "hmpnm.errors",
    "BackendError": "hmpnm.errors",
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'hmpnm' has no attribute {name!r}")
    mod = import_module(module)
    value = mod if module.endswith("." + name) else getattr(mod, name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
