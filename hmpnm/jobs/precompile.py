"""First use: compile the coupled step in a child process while this one sets up.

numba compiles a kernel at its first call and keeps it in its on-disk cache
(``cache=True``).  With an empty cache a coupled run would compile its some 50
kernels one after the other (about 20 s on one core).  When the cache lacks the
drainage step, :func:`start` launches ``python -m hmpnm.jobs.precompile``, which
compiles the step (``hmpnm.flow._core.step`` and every kernel it calls, about two
thirds of the compile) into that cache; meanwhile this process compiles some
leaves of the step and the backend's kernels (:func:`compile_here`), then builds
the network, the factorization and the pack as usual.  :meth:`Ahead.wait`, called
before the first event, blocks until the child is done: the step is then loaded
from the cache, not compiled again.  With a warm cache no child is started.

Both processes may write the same cache entries: numba writes each cache file
under a temporary name and renames it into place (``os.replace``), and an entry
compiled twice for one signature has the same key and content, so a reader sees
a whole file either way.  A child that fails or hangs costs nothing but the
time waited (at most ``timeout``): whatever is missing compiles at first call.
Set ``HMPNM_COMPILE_AHEAD=0`` to compile everything in-process, lazily.
"""

from __future__ import annotations

import os
import subprocess
import sys
from typing import Any


class Ahead:
    """A running ahead-of-time compile (or none): :meth:`wait`, then :meth:`close`."""

    def __init__(self, proc: subprocess.Popen | None, timeout: float) -> None:
        self.proc = proc
        self.timeout = timeout

    def wait(self) -> None:
        """Block until the child has compiled the step (or failed, or ``timeout`` s)."""
        if self.proc is None:
            return
        try:
            self.proc.wait(timeout=self.timeout)
        except subprocess.TimeoutExpired:
            pass

    def close(self) -> None:
        """Stop the child if it still runs (a cache entry is written whole or not)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:  # pragma: no cover - a stuck child
                self.proc.kill()
        self.proc = None

    def __enter__(self) -> Ahead:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _cached(kernel: Any, signature: tuple) -> bool:
    """Whether numba's on-disk cache holds ``kernel`` for ``signature`` (the test
    numba's own cache lookup makes; False if this numba's internals differ)."""
    try:
        cache = kernel._cache
        key = cache._index_key(signature, kernel.targetctx.codegen())
        return key in cache._cache_file._load_index()
    except Exception:
        return False


def start(dynamic: bool = True, timeout: float = 600.0) -> Ahead:
    """Launch the child compiling the drainage step, if the cache lacks it (only for
    the dynamic flow mode, and unless ``HMPNM_COMPILE_AHEAD=0``)."""
    if not dynamic or os.environ.get("HMPNM_COMPILE_AHEAD", "1") == "0":
        return Ahead(None, timeout)
    from ..flow import _core

    if all(_cached(kernel, sig) for kernel, sig in _core.ahead_of_time()[0]):
        return Ahead(None, timeout)
    proc = subprocess.Popen(
        [sys.executable, "-m", "hmpnm.jobs.precompile"],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return Ahead(proc, timeout)


def _compile(pairs: list[tuple[Any, tuple]]) -> None:
    for kernel, signature in pairs:
        kernel.compile(signature)  # loads it from the cache when it is there


def compile_here(backend: str | None) -> None:
    """This process's share: the leaves of the step the child reaches late, then the
    kernels of ``backend`` (its module's ``ahead_of_time()``, if it has one)."""
    from ..errors import BackendError
    from ..flow import _core
    from ..registry import load_backend

    _compile(_core.ahead_of_time()[1])
    if backend is None:
        return
    try:
        cls = load_backend(backend)
    except BackendError:  # the run reports it
        return
    pairs = getattr(sys.modules[cls.__module__], "ahead_of_time", None)
    if pairs is not None:
        _compile(pairs())


def main() -> int:
    """The child: compile the step (and all it calls) into the on-disk cache."""
    from ..flow import _core

    _compile(_core.ahead_of_time()[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
