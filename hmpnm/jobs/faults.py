"""What a sweep does about a damaged folder and a failed write: refuse the folder in
one line before touching it; turn a write error into one line, leaving no skeleton
of a folder it made itself."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from ..errors import CaseError
from ..io.lock import LOCK_NAME
from ..io.outdir import MARKER, OutputError

#: What a sweep makes in its folder before its first row.
_SKELETON = (MARKER, MARKER + ".tmp", LOCK_NAME, "results.csv", "rows", "runs")


def check_layout(out: Path) -> None:
    """Refuse (CaseError, one line, nothing touched) a sweep folder whose parts are not
    what a sweep writes: ``rows/`` and ``runs/`` folders, ``results.csv`` a file."""
    for name, folder in (("rows", True), ("runs", True), ("results.csv", False)):
        part = out / name
        if not os.path.lexists(part):
            continue
        if folder != part.is_dir() or not (folder or part.is_file()):
            kind = "a folder" if folder else "a file"
            raise CaseError(
                f"--out {out}: {name} is not {kind}, as a sweep writes it (a damaged sweep "
                f"folder); move {part} away or name another folder"
            )


def write_error(exc: OSError, out: Path) -> OutputError:
    """An OSError of writing a sweep's files as the one-line OutputError."""
    why = exc.strerror or str(exc)
    return OutputError(f"cannot write {exc.filename or out}: {why}")


def drop_skeleton(out: Path) -> None:
    """Remove what a sweep made in the folder ``out`` it created, before it held any
    row: its marker, lock, results.csv and empty rows/ and runs/.  Anything else there
    (a row, a run, a user's file) keeps the folder as it is.  Called by the holder of
    the folder's lock, which is released afterwards."""
    try:
        names = {p.name for p in out.iterdir()}
        if not names <= set(_SKELETON):
            return
        for sub in ("rows", "runs"):
            if (out / sub).is_dir() and next((out / sub).iterdir(), None) is not None:
                return
        for name in (MARKER, MARKER + ".tmp", "results.csv", LOCK_NAME):
            with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                (out / name).unlink()
        for sub in ("rows", "runs"):
            with contextlib.suppress(FileNotFoundError):
                (out / sub).rmdir()
        out.rmdir()
    except OSError:  # a part it cannot remove stays; the error reported is the write's
        pass


# ---------------------------------------------------------------------------------
# memory
# ---------------------------------------------------------------------------------
#: Address space a dynamic-drainage run needs per pore beyond the interpreter's,
#: at least (its fill-reducing ordering and factorization): measured 4.0–4.4 kB at
#: n = 250 and 500 on the square lattice (VmPeak), taken lower to refuse only a run
#: that cannot fit.
BYTES_PER_PORE = 3000.0

#: What SuperLU says when an allocation fails inside it (scipy raises these, not
#: MemoryError).
_SUPERLU_ALLOCATION = ("SUPERLU_MALLOC", "gstrf was called with invalid arguments")


def memory_limit() -> tuple[float, str] | None:
    """The memory this process may use (bytes) and what sets it: RLIMIT_AS, or the
    cgroup's memory.max, whichever is lower; None without either."""
    import resource

    limits = []
    soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    if soft != resource.RLIM_INFINITY:
        limits.append((float(soft), "RLIMIT_AS"))
    try:
        text = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if text.isdigit():
            limits.append((float(text), "the cgroup's memory.max"))
    except OSError:
        pass
    return min(limits) if limits else None


def _in_use() -> float:
    """This process's address space now (bytes; 0 where /proc cannot say)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                return float(line.split()[1]) * 1024
    except OSError:
        pass
    return 0.0


def _gb(b: float) -> str:
    return f"{b / 2**30:.1f} GiB"


def check_memory(case, flow_mode: str | None = None) -> None:
    """Refuse (OutOfMemory, one line, before anything is allocated) a dynamic-drainage
    run whose network cannot fit in the memory this process may use."""
    from ..errors import OutOfMemory

    limit = memory_limit()
    if limit is None or (flow_mode or case.run.flow_mode) != "dynamic":
        return
    n = case.network.n
    need = BYTES_PER_PORE * n * n
    free = limit[0] - _in_use()
    if need > free:
        raise OutOfMemory(
            f"network.n = {n}: the run needs at least {_gb(need)} of memory ({n * n} pores "
            f"x {BYTES_PER_PORE / 1e3:g} kB) and this process may use {_gb(free)} more "
            f"({limit[1]} {_gb(limit[0])}); choose a smaller n or raise the limit"
        )


@contextlib.contextmanager
def memory_guard(what: str):
    """Turn a failed allocation inside ``what`` (MemoryError, or SuperLU's errors of one)
    into OutOfMemory, one line naming memory and the limit."""
    from ..errors import OutOfMemory

    try:
        yield
    except MemoryError:
        raise OutOfMemory(f"{what}: out of memory{_limit_note()}") from None
    except (SystemError, RuntimeError) as exc:
        if not any(s in str(exc) for s in _SUPERLU_ALLOCATION):
            raise
        raise OutOfMemory(
            f"{what}: out of memory in the sparse factorization ({exc}){_limit_note()}"
        ) from None


def _limit_note() -> str:
    limit = memory_limit()
    return "" if limit is None else f"; this process may use {_gb(limit[0])} ({limit[1]})"


# ---------------------------------------------------------------------------------
# numba's cache
# ---------------------------------------------------------------------------------
def _probe(src: Path):
    """A function numba would see as defined in ``src`` (a file holding kernels)."""
    ns: dict = {}
    exec(compile("def probe():\n    pass\n", str(src), "exec"), ns)
    return ns["probe"]


def check_numba_cache() -> str:
    """Where numba will cache hmpnm's compiled kernels (``cache=True``); raise
    CacheUnavailable (one line) when NUMBA_CACHE_DIR is set but cannot be written
    (numba would silently cache elsewhere) or when no cache folder can be written
    (numba would raise "cannot cache function" at import)."""
    from numba.core import caching, config

    from ..errors import CacheUnavailable

    src = Path(__file__).resolve().parent.parent / "flow" / "_core.py"
    probe = _probe(src)

    def problem(cls) -> str | None:
        try:
            cls(probe, str(src)).ensure_cache_path()
        except OSError as exc:
            return exc.strerror or str(exc)
        return None

    try:
        locator = caching.FunctionCache._impl_class(probe).locator
    except RuntimeError:
        tried = [(caching.InTreeCacheLocator, "beside the package")]
        tried.append((caching.UserWideCacheLocator, "the user cache"))
        if config.CACHE_DIR:
            tried.insert(0, (caching.UserProvidedCacheLocator, "NUMBA_CACHE_DIR"))
        said = "; ".join(
            f"{what} {cls(probe, str(src)).get_cache_path()}: {problem(cls)}"
            for cls, what in tried
            if problem(cls)
        )
        said = said or "NUMBA_CACHE_LOCATOR_CLASSES leaves no locator"
        raise CacheUnavailable(
            f"numba can write its cache of hmpnm's compiled kernels nowhere ({said}); "
            "set NUMBA_CACHE_DIR to a writable folder"
        ) from None
    if config.CACHE_DIR and not isinstance(locator, caching.UserProvidedCacheLocator):
        why = problem(caching.UserProvidedCacheLocator) or "not used"
        raise CacheUnavailable(
            f"NUMBA_CACHE_DIR={config.CACHE_DIR}: numba cannot write there ({why}) and "
            f"would cache hmpnm's compiled kernels in {locator.get_cache_path()} instead; "
            "make it writable, or unset NUMBA_CACHE_DIR to use that cache"
        )
    return locator.get_cache_path()
