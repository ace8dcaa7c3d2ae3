"""A sweep folder: what interrupted writes leave in it, and the signals that stop a
sweep (and the worker processes' side of them)."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import CaseError
from ..io.lock import close_inherited
from ..io.outdir import foreign_entries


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
    close_inherited()


# ---------------------------------------------------------------------------------
# what interrupted writes leave, signals
# ---------------------------------------------------------------------------------
#: What a sweep writes at its folder's top level; never a link hmpnm would follow.
SWEEP_ENTRIES = ("rows", "runs", "results.csv")


def check_no_links(out: Path) -> None:
    """Refuse a sweep folder in which one of hmpnm's entries (or a run folder) is a
    link: writing or cleaning through it would touch files outside the folder."""
    links = [out / e for e in SWEEP_ENTRIES if (out / e).is_symlink()]
    runs = out / "runs"
    if not links and runs.is_dir():
        links = [p for p in runs.iterdir() if p.is_symlink()]
    if links:
        raise CaseError(
            f"--out {out}: {links[0].relative_to(out)} is a link; hmpnm does not follow "
            "links inside its folders (replace it by a folder or name another --out)"
        )


def staged_dir(out: Path, case_id: str, digest: str) -> Path:
    """Where a worker writes a case's run folder; :func:`move_into_place` moves it to
    ``runs/<case_id>`` when its row is recorded."""
    return out / "runs" / f".{case_id}.tmp-run-{digest}"


def move_into_place(staged: Path, target: Path) -> None:
    """Put the staged run folder at ``target``.  An earlier run folder there is replaced
    only while it holds nothing hmpnm did not write; else CaseError naming what, with
    both left as they are."""
    if target.exists():
        foreign = foreign_entries(target)
        if foreign:
            raise CaseError(
                f"{target}: holds {foreign[0]!r}, which hmpnm did not write, so this "
                "case's new run folder was not put there; move it away and resume with "
                "--retry-failed"
            )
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
