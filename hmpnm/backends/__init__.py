"""Mechanics backends, found by name through :mod:`hmpnm.registry`.

>>> from hmpnm.backends import get, names
>>> names()[:5]
['rigid', 'spring', 'contact', 'yade', 'liggghts']
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from ..errors import BackendError
from ..registry import ENTRY_POINT_GROUP, load_backend, register
from ..registry import backend_names as names
from .base import Backend, PackSpec, SolveInfo


def get(name: str) -> type[Backend]:
    """The backend class registered as ``name``."""
    return load_backend(name)


def available() -> list[str]:
    """The registered backends whose engine is installed here."""
    return [n for n in names() if get(n).available()]


def options_for(cls: type[Backend], options: Mapping[str, Any] | None) -> dict[str, Any]:
    """The share of ``options`` (meant for a run, a sweep or a comparison that may
    use several backends) that ``cls`` reads.  An option that no registered backend
    declares is refused in one line (a misspelt name is never dropped silently);
    where some registered backend does not declare its options, none is refused."""
    options = dict(options or {})
    mine = cls.option_names
    if mine is None:  # a backend that does not say takes all
        return options
    if set(options) <= mine:
        return options
    declared: set[str] = set()
    for n in names():
        try:
            other = get(n).option_names
        except BackendError:  # a plugin that does not load declares nothing here
            continue
        if other is None:
            return {k: v for k, v in options.items() if k in mine}
        declared |= other
    unknown = sorted(set(options) - declared)
    if unknown:
        raise BackendError(
            f"backend_options: unknown option {', '.join(map(repr, unknown))}: no backend "
            f"reads it ({cls.name} reads {', '.join(sorted(mine)) or 'none'})"
        )
    return {k: v for k, v in options.items() if k in mine}


__all__ = [
    "ENTRY_POINT_GROUP",
    "Backend",
    "PackSpec",
    "SolveInfo",
    "available",
    "get",
    "names",
    "options_for",
    "register",
]
