"""Holding a folder for one process: an OS lock on a file inside it.

Every command that writes an output folder (run, sweep, compare, render, chart,
validate, reproduce) holds it from before its first check to after its last
rename, so two hmpnm processes never write one folder.  The OS drops a flock when
its process ends, however it ends, so a crashed command leaves no lock that blocks.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from collections.abc import Iterator
from pathlib import Path

from ..errors import CaseError, HmpnmError
from .reaper import Reaper

#: The lock file: flock'ed by the process using the folder, holding its pid and
#: command; removed when that process lets the folder go.
LOCK_NAME = ".hmpnm.lock"
#: Lock files this process holds (their descriptors; a forked worker closes them).
HELD: set[int] = set()
#: Folders this process holds (real path → how many nested holds), so that a job
#: holding its folder can call a writer that holds it too.
_MINE: dict[str, int] = {}


class OutputError(HmpnmError):
    """An output could not be written (full disk, no permission): nothing was left."""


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


def _same_file(fd: int, path: str) -> bool:
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return False
    mine = os.fstat(fd)
    return (st.st_dev, st.st_ino) == (mine.st_dev, mine.st_ino)


def held(folder: str | Path) -> bool:
    """Whether this process holds ``folder``."""
    return os.path.realpath(folder) in _MINE


def close_inherited() -> None:
    """In a forked worker: close the copies of the parent's lock files, so that only
    the parent holds its folders."""
    for fd in list(HELD):
        with contextlib.suppress(OSError):
            os.close(fd)
    HELD.clear()
    _MINE.clear()


@contextlib.contextmanager
def folder_lock(folder: str | Path, what: str = "sweep") -> Iterator[Path]:
    """Hold the existing folder ``folder`` for this process while the block runs (an
    exclusive flock on its lock file, which then holds this pid and ``what``); raise
    :class:`FolderBusy` naming the holder when another process holds it.  Nested holds
    of one folder in one process are allowed (the outer one does the work)."""
    real = os.path.realpath(folder)
    path = os.path.join(real, LOCK_NAME)
    if real in _MINE:
        _MINE[real] += 1
        try:
            yield Path(path)
        finally:
            _MINE[real] -= 1
        return
    Reaper.watch_lock(Path(path))  # removed if this process dies holding it
    while True:
        # O_NOFOLLOW: a link planted as the lock file is refused, never written through
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o644)
        except OSError as exc:
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            who = _holder(fd)
            os.close(fd)
            raise FolderBusy(
                f"{folder} is in use by another hmpnm {who}; "
                "wait for it to end or choose another --out"
            ) from None
        if _same_file(fd, path):
            break
        os.close(fd)  # the holder removed that file as it let go: lock the new one
    try:
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()} {what}\n".encode(), 0)
        except OSError as exc:  # a full disk: the lock file goes again (below)
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        HELD.add(fd)
        _MINE[real] = 1
        yield Path(path)
    finally:
        _MINE.pop(real, None)
        HELD.discard(fd)
        if _same_file(fd, path):  # still ours (a replaced folder took its file along)
            with contextlib.suppress(OSError):
                os.unlink(path)
        os.close(fd)
        Reaper.release(Path(path))
