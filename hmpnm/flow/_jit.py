"""The compiled kernels' decorator: numba's ``njit`` with an on-disk cache that is
stale when any file a kernel's module imports from its own package changes.

numba keys a ``cache=True`` kernel's cache on its own file only (a hash of it), yet a
kernel is cached with the machine code of every kernel it calls compiled in.  Edit
a callee in another file and its callers keep loading the old code.  :func:`kernel`
gives the kernel a cache whose source stamp is numba's own stamp together with the
hashes of every source file its module imports from its package, transitively
(a kernel can only call a kernel of another file that its module imports).  Where
the cache lives is numba's choice as usual (``NUMBA_CACHE_DIR``, beside the package,
the user cache; ``NUMBA_CACHE_LOCATOR_CLASSES``).

At import, as numba's own ``cache=True`` does for the kernel's file, decorating a
kernel reads and hashes its module's file and those it imports (each parsed and
hashed once per process, again only if its size or time changed); nothing else.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from numba import njit
from numba.core.caching import CompileResultCacheImpl, FunctionCache, _CacheLocator


def _module_file(path: Path) -> list[Path]:
    """The source file of the module or package at ``path`` (no suffix), if any."""
    for f in (path.with_suffix(".py"), path / "__init__.py"):
        if f.is_file():
            return [f]
    return []


# An import statement: "from .mod import a, b", "from pkg.mod import (a, b)", "import pkg.mod".
# A text scan, not a parse (a fifth of the import time): one in a docstring or a comment
# only widens the stamp, which costs a recompile, never a stale result.
_FROM = re.compile(r"^[ \t]*from[ \t]+(\.*)([\w.]*)[ \t]+import[ \t]+(\([^)]*\)|[^\n]*)", re.M)
_IMPORT = re.compile(r"^[ \t]*import[ \t]+([^\n]*)", re.M)


def _names(text: str) -> list[str]:
    text = re.sub(r"#[^\n]*", "", text).strip("() \t\n")
    return [w.split()[0] for w in text.replace("\n", " ").split(",") if w.strip()]


@functools.cache
def _imports(path: Path, st_mtime: float, st_size: int) -> tuple[Path, ...]:
    """The files of its own package that the module at ``path`` imports, directly."""
    here = path.parent
    top = here if (here / "__init__.py").is_file() else None
    while top is not None and (top.parent / "__init__.py").is_file():
        top = top.parent
    if top is None:
        return ()
    text = path.read_text(encoding="utf-8")
    out: list[Path] = []
    for dots, module, names in _FROM.findall(text):
        if dots:
            base = here.parents[len(dots) - 2] if len(dots) > 1 else here
        elif module.split(".")[0] == top.name:
            base = top.parent
        else:
            continue
        mod = base.joinpath(*module.split(".")) if module else base
        out += _module_file(mod)
        for name in _names(names):  # from . import _module
            out += _module_file(mod / name)
    for names in _IMPORT.findall(text):
        for name in _names(names):
            if name.split(".")[0] == top.name:
                out += _module_file(top.parent.joinpath(*name.split(".")))
    return tuple(f.resolve() for f in out)


def sources(path: str | os.PathLike) -> tuple[Path, ...]:
    """The module at ``path`` and every file of its package it imports, transitively
    (sorted): the files a kernel defined there can take compiled code from."""
    seen: set[Path] = set()
    todo = [Path(path).resolve()]
    while todo:
        f = todo.pop()
        if f in seen or not f.is_file():  # (a zipped package: numba's own stamp only)
            continue
        seen.add(f)
        st = f.stat()
        todo += _imports(f, st.st_mtime, st.st_size)
    return tuple(sorted(seen))


@functools.cache
def _hash(path: Path, st_mtime: float, st_size: int) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def source_stamp(path: str | os.PathLike) -> tuple[tuple[str, str], ...]:
    """(file name, sha256) of :func:`sources` of ``path``."""
    out = []
    for f in sources(path):
        st = f.stat()
        out.append((f.name, _hash(f, st.st_mtime, st.st_size)))
    return tuple(out)


class _CoveringLocator(_CacheLocator):
    """numba's locator for the kernel, its source stamp widened to :func:`source_stamp`."""

    def __init__(self, inner: _CacheLocator, py_file: str) -> None:
        self._inner = inner
        self._py_file = py_file

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return self._inner.get_cache_path()

    def get_source_stamp(self) -> Any:
        return self._inner.get_source_stamp(), source_stamp(self._py_file)

    def get_disambiguator(self) -> str:
        return self._inner.get_disambiguator()

    @classmethod
    def from_function(cls, py_func, py_file):  # pragma: no cover - never chosen by numba
        return None


class _CoveringImpl(CompileResultCacheImpl):
    def __init__(self, py_func: Callable) -> None:
        super().__init__(py_func)  # numba's locator choice, or its "cannot cache" error
        self._locator = _CoveringLocator(self._locator, inspect.getfile(py_func))


class KernelCache(FunctionCache):
    """numba's function cache, stale when a file the kernel's module imports changes."""

    _impl_class = _CoveringImpl


def kernel(fn: Callable | None = None, **options: Any) -> Any:
    """``numba.njit(**options)`` with a :class:`KernelCache` (``@kernel`` or
    ``@kernel(inline="always")``); ``cache`` is not an option: it is always on."""

    def wrap(f: Callable) -> Any:
        dispatcher = njit(**options)(f)
        dispatcher._cache = KernelCache(dispatcher.py_func)  # what cache=True sets, widened
        return dispatcher

    return wrap if fn is None else wrap(fn)
