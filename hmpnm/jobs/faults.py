"""What a sweep does about a damaged folder and a failed write: refuse the folder in
one line before touching it; turn a write error into one line, leaving no skeleton
of a folder it made itself."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from ..errors import CaseError
from ..io.outdir import MARKER, OutputError
from .folder import LOCK_NAME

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
