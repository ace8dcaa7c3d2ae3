"""Nothing left behind by a killed hmpnm: a small watcher process removes what the
killed one was writing.

The watcher reads a pipe from the hmpnm process.  Paths to remove (a temporary
folder, a target folder hmpnm created) are sent as they appear and withdrawn when
they are placed; when the pipe ends without "done" — the hmpnm process ended
however it ended, SIGKILL included — the watcher removes what is still listed and
exits.  It runs in its own session, so a terminal's Ctrl-C does not reach it.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import threading
from pathlib import Path

_LOCK = threading.Lock()

#: The watcher: Python without site packages, stdlib only.  "+ PATH" lists a folder
#: to remove, "? PATH" a folder to remove only if it holds nothing but a free lock
#: file named by "L", "L PATH" a lock file to remove if nobody holds it, "R OLD\0PATH"
#: a folder to rename back to PATH if PATH is gone, "- PATH" withdraws any,
#: "done" ends the watch with nothing removed (paths as the hex of their bytes: any
#: byte may be in a file name).
_WATCHER = r"""
import fcntl, os, shutil, sys, time
remove, if_empty, locks, lock_files, restore = set(), set(), set(), set(), {}
def take(fd):
    # the dead process's files close one by one: its lock may outlive the pipe's end
    for _ in range(200):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            time.sleep(0.01)
    return False
for line in sys.stdin.buffer:
    op, _, hexpath = line.decode().strip().partition(" ")
    path = os.fsdecode(bytes.fromhex(hexpath))
    if op == "done":
        sys.exit(0)
    if op == "+":
        remove.add(path)
    elif op == "?":
        if_empty.add(path)
    elif op == "R":
        old_path, _, target = path.partition("\0")
        restore[old_path] = target
    elif op == "L":
        locks.add(path)
        lock_files.add(path)
    elif op == "-":
        restore.pop(path, None)
        remove.discard(path)
        if_empty.discard(path)
        locks.discard(path)
for old_path, target in restore.items():  # a replacement cut short: the old back
    try:
        if os.path.isdir(old_path) and not os.path.lexists(target):
            os.rename(old_path, target)
    except OSError:
        pass
for lock in locks:  # a lock file the killed process held and nobody holds now
    try:
        fd = os.open(lock, os.O_RDWR | os.O_NOFOLLOW)
    except OSError:
        continue
    try:
        st, now = os.fstat(fd), os.lstat(lock)
        if take(fd) and (st.st_dev, st.st_ino) == (now.st_dev, now.st_ino):
            os.unlink(lock)
    except OSError:
        pass
    finally:
        os.close(fd)
for path in remove:
    if os.path.isdir(path) and not os.path.islink(path):
        shutil.rmtree(path, ignore_errors=True)
for path in sorted(if_empty, key=len, reverse=True):
    try:
        names = os.listdir(path)
        mine = {n for n in names if os.path.join(path, n) in lock_files}
        if set(names) - mine or len(mine) > 1 or os.path.islink(path):
            continue
        for name in mine:
            lock = os.path.join(path, name)
            fd = os.open(lock, os.O_RDWR | os.O_NOFOLLOW)
            try:
                if not take(fd):  # somebody holds it now
                    continue
                os.unlink(lock)
            finally:
                os.close(fd)
        os.rmdir(path)
    except OSError:
        pass
"""


class Reaper:
    """The watcher of this process's output writes (one per process, started at first
    use; a forked worker starts its own)."""

    _proc: subprocess.Popen | None = None
    _pid: int | None = None

    @classmethod
    def _send(cls, line: str) -> None:
        with _LOCK:  # one watcher per process, whichever thread starts it
            cls._send_locked(line)

    @classmethod
    def _send_locked(cls, line: str) -> None:
        if cls._proc is None or cls._pid != os.getpid():
            cls._proc = subprocess.Popen(
                [sys.executable, "-S", "-c", _WATCHER],
                stdin=subprocess.PIPE,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                start_new_session=True,
                close_fds=True,
            )
            cls._pid = os.getpid()
        assert cls._proc.stdin is not None
        with contextlib.suppress(OSError):
            cls._proc.stdin.write(line.encode() + b"\n")
            cls._proc.stdin.flush()

    @classmethod
    def watch(cls, path: Path, *, only_if_empty: bool = False) -> None:
        """Remove the folder ``path`` if this process dies before :meth:`release`
        (``only_if_empty``: only while it holds nothing but a free lock file)."""
        cls._send(f"{'?' if only_if_empty else '+'} {_hex(path)}")

    @classmethod
    def watch_restore(cls, old: Path, target: Path) -> None:
        """Rename ``old`` back to ``target`` if this process dies before :meth:`release`
        of ``old`` while ``target`` does not exist."""
        both = os.fsencode(os.path.realpath(old)) + b"\0" + os.fsencode(os.path.abspath(target))
        cls._send(f"R {both.hex()}")

    @classmethod
    def watch_lock(cls, path: Path) -> None:
        """Remove the lock file ``path`` if this process dies holding it."""
        cls._send(f"L {_hex(path)}")

    @classmethod
    def release(cls, path: Path) -> None:
        """``path`` is placed (or gone): leave it alone."""
        if cls._proc is not None and cls._pid == os.getpid():
            cls._send(f"- {_hex(path)}")


def _hex(path: Path) -> str:
    return os.fsencode(os.path.realpath(path)).hex()
