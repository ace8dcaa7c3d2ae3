"""Mechanics backends, found by name.

>>> from hmpnm.backends import get, names
>>> names()
['rigid', 'spring', 'yade', 'liggghts']
"""

from __future__ import annotations

from importlib import import_module

from ..errors import BackendError
from .base import Backend, PackSpec, SolveInfo

# name -> "module:Class"; modules load on first use (the DEM ones are heavy).
_REGISTRY: dict[str, str] = {
    "rigid": "hmpnm.backends.rigid:RigidBackend",
    "spring": "hmpnm.backends.spring:SpringBackend",
    "yade": "hmpnm.backends.yade:YadeBackend",
    "liggghts": "hmpnm.backends.liggghts:LiggghtsBackend",
}


def register(name: str, target: str | type[Backend]) -> None:
    """Add a backend: a class, or "module:Class" to import on first use."""
    if isinstance(target, type):
        target = f"{target.__module__}:{target.__qualname__}"
    _REGISTRY[name] = target


def names() -> list[str]:
    """Every registered backend name."""
    return list(_REGISTRY)


def get(name: str) -> type[Backend]:
    """The backend class registered as ``name``."""
    target = _REGISTRY.get(name)
    if target is None:
        known = ", ".join(names())
        raise BackendError(f"unknown backend {name!r}; known backends: {known}")
    module, cls = target.split(":")
    return getattr(import_module(module), cls)


def available() -> list[str]:
    """The registered backends whose engine is installed here."""
    return [n for n in names() if get(n).available()]


__all__ = ["Backend", "PackSpec", "SolveInfo", "available", "get", "names", "register"]
