"""Output folders hmpnm owns: claimed before any work, written whole or not at all,
and never holding anything of the user's that hmpnm would delete.

Every output folder carries a marker file, ``.hmpnm-output.json``, saying which
command wrote it and listing the files it wrote.  A target is accepted when it
does not exist, is an empty folder, or holds an earlier output of the same
command — which is resumed (sweeps) or, only with ``overwrite``, replaced
(runs).  Anything else is refused with one line naming the path, before
anything is written or deleted.  Replacing deletes only the files the marker
lists; a folder holding anything else is refused even with ``overwrite``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import CaseError, HmpnmError
from .atomic import apply_umask

MARKER = ".hmpnm-output.json"


class OutputError(HmpnmError):
    """An output could not be written (full disk, no permission): nothing was left."""


def _describe(exc: OSError) -> str:
    return exc.strerror or (errno.errorcode.get(exc.errno or 0) or str(exc))


def read_marker(folder: Path) -> dict | None:
    """The marker of an hmpnm output folder, or None if it has none (or a broken one)."""
    try:
        data = json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and "command" in data else None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_temps(target: Path) -> None:
    """Remove ``.NAME.tmp-*`` / ``.NAME.old-*`` siblings that a killed hmpnm left: only
    folders with hmpnm's marker whose writing process is gone."""
    parent = target.parent
    if not parent.is_dir():
        return
    for prefix in (f".{target.name}.tmp-", f".{target.name}.old-"):
        for p in parent.glob(prefix + "*"):
            marker = read_marker(p) if p.is_dir() else None
            if marker is not None and not _pid_alive(int(marker.get("pid", -1))):
                shutil.rmtree(p, ignore_errors=True)


def _foreign(folder: Path, marker: dict) -> list[str]:
    """Entries of ``folder`` that the marker does not list (not written by hmpnm)."""
    listed = {MARKER, *marker.get("files", [])}
    tops = {f.split("/", 1)[0] for f in listed}
    found = []
    for p in folder.rglob("*"):
        rel = p.relative_to(folder).as_posix()
        if p.is_dir():
            if rel not in tops and not any(f.startswith(rel + "/") for f in listed):
                found.append(rel)
        elif rel not in listed:
            found.append(rel)
    return sorted(found)


def probe(folder: Path, what: str) -> None:
    """Refuse a folder hmpnm cannot create files in (permissions, a read-only or
    pseudo file system): a hidden folder is made there and removed at once."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".hmpnm-probe-", dir=folder))
    except OSError as exc:
        raise CaseError(f"{what}: cannot write in {folder} ({_describe(exc)})") from None


#: What the temporary siblings add to a target's name: ".", ".tmp-" and mkdtemp's 8.
_SIBLING_EXTRA = 1 + 5 + 8


def check_name(path: Path, what: str) -> None:
    """A target needs a name of its own (not '.', '..' or empty: its temporary sibling
    and the final rename are named after it) short enough for that sibling."""
    if path.name in ("", ".", ".."):
        raise CaseError(f"{what}: name the output folder itself (not '.', '..' or empty)")
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    try:
        name_max = os.pathconf(parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    limit = name_max - _SIBLING_EXTRA
    size = len(os.fsencode(path.name))
    if size > limit:
        raise CaseError(f"{what}: the name is {size} bytes long; at most {limit} here")


def _check_parent(path: Path, what: str) -> None:
    """The nearest existing folder above ``path`` must take new files."""
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise CaseError(f"{what}: {parent} is not a folder")
    probe(parent, what)


def check_file_target(path: str | Path, *, overwrite: bool = False) -> Path:
    """Refuse ``path`` as a file output unless it can be written, and replace an
    existing file only with ``overwrite`` (CaseError, one line, nothing touched)."""
    path = Path(path)
    what = f"--out {path}"
    if path.is_dir():
        raise CaseError(f"{what}: is a folder; name a file")
    check_name(path, what)
    if path.exists() and not overwrite:
        raise CaseError(f"{what}: exists; add --overwrite to replace it")
    _check_parent(path, what)
    return path


def check_target(
    path: str | Path, command: str, *, overwrite: bool = False, resume: bool = False
) -> Path:
    """Refuse ``path`` as the output of ``hmpnm COMMAND`` unless it is new, empty, or an
    earlier output of the same command (resumed with ``resume``, replaced with
    ``overwrite``).  Raises CaseError (one line) and touches nothing."""
    path = Path(path)
    what = f"--out {path}"
    check_name(path, what)
    if path.is_symlink() and not path.exists():
        raise CaseError(f"{what}: is a dangling link")
    _check_parent(path, what)
    if not path.exists():
        return path
    if not path.is_dir():
        raise CaseError(f"{what}: exists and is not a folder; name a new or empty folder")
    probe(path, what)
    try:
        empty = next(path.iterdir(), None) is None
    except OSError as exc:
        raise CaseError(f"{what}: cannot read it ({_describe(exc)})") from None
    if empty:
        return path
    marker = read_marker(path)
    if marker is None or marker.get("command") != command:
        by = f"`hmpnm {marker['command']}`" if marker else "hmpnm"
        raise CaseError(
            f"{what}: is not empty and holds no earlier `hmpnm {command}` output "
            f"(written by {by if marker else 'someone else'}); name a new or empty folder"
        )
    if resume:
        return path
    if not overwrite:
        raise CaseError(
            f"{what}: holds an earlier `hmpnm {command}` output; add --overwrite to replace it"
        )
    foreign = _foreign(path, marker)
    if foreign:
        raise CaseError(
            f"{what}: holds {foreign[0]!r}, which hmpnm did not write; "
            "move it away or name another folder"
        )
    return path


def _write_marker(folder: Path, command: str, files: list[str]) -> None:
    from .._version import __version__

    data = {"command": command, "hmpnm_version": __version__, "pid": os.getpid(), "files": files}
    tmp = folder / (MARKER + ".tmp")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    apply_umask(tmp)
    os.replace(tmp, folder / MARKER)


def claim(folder: str | Path, command: str) -> Path:
    """Create ``folder`` (if needed) as an output of ``hmpnm COMMAND`` that is filled in
    place (sweeps, reports); call :func:`check_target` first."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        apply_umask(folder)
        if read_marker(folder) is None:
            _write_marker(folder, command, [])
    except OSError as exc:
        raise OutputError(f"cannot write {folder}: {_describe(exc)}") from None
    return folder


def record(folder: str | Path, command: str) -> None:
    """Update the marker's file list of a claimed folder with what it holds now."""
    folder = Path(folder)
    marker = read_marker(folder) or {}
    files = set(marker.get("files", []))
    files |= {
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if p.is_file() and p.name not in (MARKER, MARKER + ".tmp")
    }
    _write_marker(folder, command, sorted(files))


@contextlib.contextmanager
def replacing(target: str | Path, command: str) -> Iterator[Path]:
    """Yield a fresh temporary folder beside ``target``; on success it replaces
    ``target`` (checked with :func:`check_target` first) in one rename, on any
    failure it is removed and an OSError becomes a one-line OutputError."""
    target = Path(target)
    _remove_stale_temps(target)
    tmp: Path | None = None
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
        apply_umask(tmp)
        _write_marker(tmp, command, [])
        yield tmp
        files = sorted(
            p.relative_to(tmp).as_posix()
            for p in tmp.rglob("*")
            if p.is_file() and p.name != MARKER
        )
        _write_marker(tmp, command, files)
        if target.exists() or target.is_symlink():
            old = target.with_name(f".{target.name}.old-{os.getpid()}")
            os.replace(target, old)
            os.replace(tmp, target)
            if old.is_symlink():  # --out named a link to a folder: drop the link only
                old.unlink()
            else:
                shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
        tmp = None
    except OSError as exc:
        where = exc.filename or target
        raise OutputError(f"cannot write {where}: {_describe(exc)}") from None
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
