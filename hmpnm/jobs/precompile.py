"""First use: compile the coupled step in a child process while this one sets up.

numba compiles a kernel at its first call and keeps it in its on-disk cache
(``cache=True``).  With an empty cache a coupled run would compile its some 50
kernels one after the other (about 20 s on one core).  When the cache lacks the
drainage step, :func:`start` launches ``python -m hmpnm.jobs.precompile``, which
compiles the step (``hmpnm.flow._step.step`` and every kernel it calls, about two
thirds of the compile) into that cache; meanwhile this process compiles some
leaves of the step, the backend's kernels and ``invade`` (:func:`compile_here`;
who compiles what is ``hmpnm.flow._core.ahead_of_time()``), then builds the
network, the factorization and the pack as usual.  The child compiles ``interval``
(most of the step), waits until this process closes its stdin (its share is in
the cache), then compiles ``step``, loading the rest.  :meth:`Ahead.wait`, called
before the first event, blocks until the child is done: the step is then loaded
from the cache, not compiled again.  With a warm cache no child is started.

Both processes may write the same cache entries: numba writes each cache file
under a temporary name and renames it into place (``os.replace``), and an entry
compiled twice for one signature has the same key and content, so a reader sees
a whole file either way (one reading the index before the data file is there
just compiles the kernel itself).  A child that fails or hangs costs nothing but the
time waited (at most ``timeout``): whatever is missing compiles at first call.
Set ``HMPNM_COMPILE_AHEAD=0`` to compile everything in-process, lazily.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from typing import Any


class Ahead:
    """A running ahead-of-time compile (or none): :meth:`wait`, then :meth:`close`."""

    def __init__(self, proc: subprocess.Popen | None, timeout: float) -> None:
        self.proc = proc
        self.timeout = timeout

    def release(self) -> None:
        """Let the child go on to the step: this process's share is in the cache (or
        never will be).  Closing its stdin is the signal."""
        if self.proc is not None and self.proc.stdin is not None:
            try:
                self.proc.stdin.close()
            except OSError:  # pragma: no cover - the child is gone
                pass

    def wait(self) -> None:
        """Block until the child has compiled the step (or failed, or ``timeout`` s)."""
        if self.proc is None:
            return
        self.release()
        try:
            self.proc.wait(timeout=self.timeout)
        except subprocess.TimeoutExpired:
            pass

    def close(self) -> None:
        """Stop the child if it still runs (a cache entry is written whole or not)."""
        if self.proc is not None:
            self.release()
            if self.proc.poll() is None:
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
    """Whether numba's on-disk cache holds ``kernel`` for ``signature``: its key in
    the index and the data file it names (numba writes the index first), the test
    numba's own lookup makes.  False if this numba's internals differ."""
    try:
        cache = kernel._cache
        key = cache._index_key(signature, kernel.targetctx.codegen())
        files = cache._cache_file
        name = files._load_index().get(key)
        return name is not None and os.path.exists(files._data_path(name))
    except Exception:
        return False


def start(dynamic: bool = True, timeout: float = 600.0) -> Ahead:
    """Launch the child compiling the drainage step, if the cache lacks it (only for
    the dynamic flow mode, and unless ``HMPNM_COMPILE_AHEAD=0``)."""
    if not dynamic or os.environ.get("HMPNM_COMPILE_AHEAD", "1") == "0":
        return Ahead(None, timeout)
    from ..flow import _core

    if all(_cached(kernel, sig) for kernel, sig in _core.ahead_of_time().child_last):
        return Ahead(None, timeout)
    from .folder import _die_with_parent

    # The child dies with this process (PR_SET_PDEATHSIG, set between fork and exec):
    # a killed run leaves no compile going on.
    proc = subprocess.Popen(
        [sys.executable, "-m", "hmpnm.jobs.precompile"],
        stdin=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        preexec_fn=_die_with_parent,
    )
    return Ahead(proc, timeout)


def _compile(pairs: list[tuple[Any, tuple]]) -> None:
    for kernel, signature in pairs:
        kernel.compile(signature)  # loads it from the cache when it is there


def compile_here(backend: str | None, ahead: Ahead, patience: float = 30.0) -> None:
    """This process's share while the child compiles the step (see
    ``hmpnm.flow._core.AheadOfTime``): the leaves of the step, the kernels of
    ``backend`` (its module's ``ahead_of_time()``, if it has one), then the kernels
    the step reaches last, once the child has cached the callee they share (waiting
    at most ``patience`` s); then it lets the child go on to the step."""
    from ..errors import BackendError
    from ..flow import _core
    from ..registry import load_backend

    plan = _core.ahead_of_time()
    try:
        _compile(plan.here)
        if backend is not None:
            try:
                cls = load_backend(backend)
            except BackendError:  # the run reports it
                cls = None
            pairs = getattr(sys.modules[cls.__module__], "ahead_of_time", None) if cls else None
            if pairs is not None:
                _compile(pairs())
        deadline = time.monotonic() + patience
        while not _cached(*plan.after):
            if ahead.proc is None or ahead.proc.poll() is not None or time.monotonic() > deadline:
                return  # the child is gone, or slow: it compiles them itself
            time.sleep(0.05)
        _compile(plan.late)
    finally:
        ahead.release()


def main() -> int:
    """The child: compile the step (and all it calls) into the on-disk cache, leaving
    the kernels the parent compiles meanwhile until it says they are there."""
    from ..flow import _core

    plan = _core.ahead_of_time()
    _compile(plan.child_first)
    sys.stdin.read()  # until the parent closes it: its share is cached, or never will be
    _compile(plan.child_last)
    return 0


if __name__ == "__main__":
    sys.exit(main())
