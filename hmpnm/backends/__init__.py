"""Mechanics backends, found by name through :mod:`hmpnm.registry`.

>>> from hmpnm.backends import get, names
>>> names()[:5]
['rigid', 'spring', 'contact', 'yade', 'liggghts']
"""

from __future__ import annotations

from ..registry import ENTRY_POINT_GROUP, load_backend, register
from ..registry import backend_names as names
from .base import Backend, PackSpec, SolveInfo


def get(name: str) -> type[Backend]:
    """The backend class registered as ``name``."""
    return load_backend(name)


def available() -> list[str]:
    """The registered backends whose engine is installed here."""
    return [n for n in names() if get(n).available()]


__all__ = [
    "ENTRY_POINT_GROUP",
    "Backend",
    "PackSpec",
    "SolveInfo",
    "available",
    "get",
    "names",
    "register",
]
