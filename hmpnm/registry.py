"""The backend registry: backend names and where their classes live.

Only names and ``"module:Class"`` strings: a class is imported when it is
asked for, so a case can be validated against the registry without loading
any backend.  Another package adds backends through the ``hmpnm.backends``
entry-point group (``name = "module:Class"``), as xarray's engines do, or at
run time with :func:`register`.
"""

from __future__ import annotations

import os
import sys
from importlib import import_module
from importlib.metadata import entry_points
from typing import Any

from .errors import BackendError

#: The entry-point group other packages register backends in.
ENTRY_POINT_GROUP = "hmpnm.backends"

_BUILTIN: dict[str, str] = {
    "rigid": "hmpnm.backends.rigid:RigidBackend",
    "spring": "hmpnm.backends.spring:SpringBackend",
    "contact": "hmpnm.backends.contact:ContactBackend",
    "yade": "hmpnm.backends.dem.yade:YadeBackend",
    "liggghts": "hmpnm.backends.dem.liggghts:LiggghtsBackend",
}
_REGISTERED: dict[str, str] = {}
_SCANNED: dict[tuple, dict[str, str]] = {}


def register(name: str, target: str | type) -> None:
    """Add a backend: a class, or "module:Class" to import on first use."""
    if isinstance(target, type):
        target = f"{target.__module__}:{target.__qualname__}"
    _REGISTERED[name] = target


def _path_key() -> tuple:
    """sys.path with each folder's modification time: installing a package adds its
    .dist-info to a folder of it (a new mtime) or adds a folder."""
    key = []
    for entry in sys.path:
        try:
            key.append((entry, os.stat(entry or ".").st_mtime_ns))
        except OSError:
            key.append((entry, None))
    return tuple(key)


def _entry_points() -> dict[str, str]:
    # A metadata scan costs some 30 ms: once per state of sys.path, so a package
    # installed after hmpnm was imported is still found.
    key = _path_key()
    if key not in _SCANNED:
        _SCANNED.clear()
        _SCANNED[key] = {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}
    return _SCANNED[key]


def _table() -> dict[str, str]:
    # built-ins win a clash
    table = dict(_entry_points())
    table.update(_REGISTERED)
    table.update(_BUILTIN)
    return table


def backend_names() -> list[str]:
    """Every registered backend name, the built-in ones first."""
    return [*_BUILTIN, *sorted(set(_table()) - set(_BUILTIN))]


def load_backend(name: str) -> Any:
    """The backend class registered as ``name``."""
    target = _table().get(name)
    if target is None:
        known = ", ".join(backend_names())
        raise BackendError(f"unknown backend {name!r}; known backends: {known}")
    module, _, attr = target.partition(":")
    try:
        return getattr(import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise BackendError(f"backend {name!r} ({target}) cannot be loaded: {exc}") from exc
