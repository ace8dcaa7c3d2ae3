"""Holding a sweep folder: its lock, what interrupted writes leave, and the signals
that stop a sweep (and the worker processes' side of them)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import CaseError


# ---------------------------------------------------------------------------------
# running one case (in a worker)
# ---------------------------------------------------------------------------------
def _die_with_parent() -> None:
    """End this process when the sweep that started it dies."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


def worker_init() -> None:
    """Worker initializer: die with the sweep; leave SIGINT to it (a terminal's Ctrl-C
    reaches the whole process group, and the sweep stops its workers); take SIGTERM's
    default (the sweep's handler was forked along); close the forked copies of the
    sweep's folder locks, so that only the sweep itself holds them."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    for fd in list(_HELD):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


# ---------------------------------------------------------------------------------
# holding a folder: the lock, what interrupted writes leave, signals
# ---------------------------------------------------------------------------------
#: The lock file of a sweep (or reproduction) folder: flock'ed by the process using
#: the folder and holding its pid.  The OS drops a flock when its process ends, however
#: it ends, so a crashed sweep leaves no lock that blocks.
LOCK_NAME = ".hmpnm.lock"
#: Lock files this process holds (their descriptors; a forked worker closes them).
_HELD: set[int] = set()


class FolderBusy(CaseError):
    """Another live hmpnm process is using the folder."""


def _holder(fd: int) -> str:
    """Who holds the lock of ``fd``: "sweep (pid N)" from the lock file."""
    for _ in range(50):  # the holder writes its pid just after taking the lock
        words = os.pread(fd, 200, 0).decode(errors="replace").split()
        if words:
            what = words[1] if len(words) > 1 else "process"
            return f"{what} (pid {words[0]})"
        time.sleep(0.01)
    return "process (pid unknown)"  # pragma: no cover


@contextlib.contextmanager
def folder_lock(folder: str | Path, what: str = "sweep") -> Iterator[Path]:
    """Hold ``folder`` for this process while the block runs (an exclusive flock on
    its lock file, which then holds this pid); raise :class:`FolderBusy` naming the
    holder's pid when another process holds it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusy(
                f"{folder} is in use by another hmpnm {_holder(fd)}; "
                "wait for it to end or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {what}\n".encode(), 0)
        _HELD.add(fd)
        yield path
    finally:
        _HELD.discard(fd)
        os.close(fd)


def staged_dir(out: Path, case_id: str, digest: str) -> Path:
    """Where a worker writes a case's run folder; :func:`move_into_place` moves it to
    ``runs/<case_id>`` when its row is recorded."""
    return out / "runs" / f".{case_id}.tmp-run-{digest}"


def move_into_place(staged: Path, target: Path) -> None:
    if target.exists():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        if old.exists():
            shutil.rmtree(old)
        os.replace(target, old)
        os.replace(staged, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staged, target)


def remove_leftovers(out: Path) -> None:
    """Delete what interrupted writes leave in a sweep folder: run folders being
    written or staged (``runs/.ID.tmp-*``), temporary files of atomic writes
    (``rows/.*``, ``.results.csv.*``).  A run folder caught mid-replacement
    (``runs/.ID.old-PID`` without ``runs/ID``) is put back.  Only for the holder of
    the folder's lock: another process's writes in progress look the same."""
    runs = out / "runs"
    for p in runs.iterdir() if runs.is_dir() else ():
        if not p.name.startswith("."):
            continue
        if ".old-" in p.name:
            target = runs / p.name[1:].rsplit(".old-", 1)[0]
            if not target.exists():
                os.replace(p, target)
                continue
        elif ".tmp-" not in p.name:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    rows = out / "rows"
    for p in rows.glob(".*") if rows.is_dir() else ():
        if p.is_file():
            p.unlink(missing_ok=True)
    for p in out.glob(".results.csv.*"):
        p.unlink(missing_ok=True)


class Stop(BaseException):
    """Raised by the signal handler in the main thread: unwinds a sweep to its cleanup."""


class SweepSignals:
    """SIGINT and SIGTERM while a sweep runs.  The first one raises :class:`Stop` in
    the main thread — while ``armed`` (running cases), at once; inside ``critical``
    (recording a row), when it ends — and otherwise, like every later one, is only
    noted in ``signum``.  Installed only from the main thread."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._armed = False
        self._raised = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> SweepSignals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, signal.SIG_DFL if old is None else old)

    def _handle(self, signum: int, frame: object) -> None:
        if self.signum is None:
            self.signum = signum
        self._stop_if_asked()

    def _stop_if_asked(self) -> None:
        if self._armed and self.signum is not None and not self._raised:
            self._raised = True
            raise Stop

    @contextlib.contextmanager
    def armed(self) -> Iterator[None]:
        self._armed = True
        try:
            self._stop_if_asked()  # a signal before the cases started
            yield
        finally:
            self._armed = False

    @contextlib.contextmanager
    def critical(self) -> Iterator[None]:
        armed, self._armed = self._armed, False
        try:
            yield
        finally:
            self._armed = armed
        self._stop_if_asked()
