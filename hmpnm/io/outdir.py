"""Output folders hmpnm owns: claimed before any work, written whole or not at all,
and never holding anything of the user's that hmpnm would delete.

Every output folder carries a marker file, ``.hmpnm-output.json``, saying which
command wrote it and listing the files it wrote.  A target is accepted when it
does not exist, is an empty folder, or holds an earlier output of the same
command — which is resumed (sweeps) or, only with ``overwrite``, replaced
(runs).  Anything else is refused with one line naming the path, before
anything is written or deleted.  Replacing deletes only the files the marker
lists, each with the content it was written with; a folder holding anything else
(or a listed file since changed) is refused even with ``overwrite``.

Every command holds its target (:func:`holding`, an OS lock, :mod:`hmpnm.io.lock`)
from before its checks to after its last rename; the checks are repeated under the
lock and once more at the rename, and nothing outside the target is touched:
links inside it are never followed.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import hashlib
import json
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import CaseError
from .atomic import apply_umask
from .lock import LOCK_NAME, OutputError, folder_lock, held
from .reaper import Reaper

MARKER = ".hmpnm-output.json"


def _describe(exc: OSError) -> str:
    return exc.strerror or (errno.errorcode.get(exc.errno or 0) or str(exc))


def read_marker(folder: Path) -> dict | None:
    """The marker of an hmpnm output folder, or None if it has none or a damaged one
    (not JSON, a link, too large, or fields of the wrong type)."""
    path = folder / MARKER
    try:
        if path.is_symlink() or not path.is_file() or path.stat().st_size > 64 << 20:
            return None
        data = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("command"), str):
        return None
    files, sums = data.get("files", []), data.get("sha256", {})
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        return None
    if not isinstance(sums, dict) or not all(isinstance(v, str) for v in sums.values()):
        return None
    pid = data.get("pid", -1)
    if isinstance(pid, bool) or not isinstance(pid, int):
        return None
    return data


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _entries(folder: Path) -> tuple[list[str], list[str]]:
    """(files, folders) under ``folder`` as relative paths, links among the files
    (never followed)."""
    files, dirs = [], []
    for root, dnames, fnames in os.walk(folder, followlinks=False):
        rel = Path(root).relative_to(folder)
        for d in list(dnames):
            p = Path(root) / d
            if p.is_symlink():
                dnames.remove(d)
                files.append((rel / d).as_posix())
            else:
                dirs.append((rel / d).as_posix())
        files.extend((rel / f).as_posix() for f in fnames)
    return files, dirs


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale_temps(target: Path) -> None:
    """Tidy what a killed hmpnm left beside the held ``target``: its own temporary
    folders (``.NAME.tmp-*``, a valid hmpnm marker whose process is gone) are removed;
    a ``.NAME.old-*`` (a replacement cut short) is put back if the target is gone, and
    removed only where it holds nothing hmpnm did not write."""
    parent = target.parent
    if not parent.is_dir():
        return
    for p in sorted(parent.glob(f".{glob.escape(target.name)}.*")):
        kind = p.name[len(target.name) + 1 :][:5]
        if kind not in (".tmp-", ".old-") or p.is_symlink() or not p.is_dir():
            continue
        marker = read_marker(p)
        if marker is None or marker["pid"] == os.getpid() or _pid_alive(marker["pid"]):
            continue
        with contextlib.suppress(OSError):
            if kind == ".old-" and not os.path.lexists(target):
                os.rename(p, target)
            elif kind == ".tmp-" or not _foreign(p, marker):
                shutil.rmtree(p)


#: What hmpnm itself keeps in a folder besides the listed files.
_OWN = {MARKER, MARKER + ".tmp", LOCK_NAME}


def _foreign(folder: Path, marker: dict) -> list[str]:
    """Entries of ``folder`` that hmpnm did not write: not listed by the marker, a
    link, or a listed file whose content is not the one the marker records."""
    listed = set(marker.get("files", []))
    sums = marker.get("sha256", {})
    files, dirs = _entries(folder)
    found = []
    for rel in files:
        if rel in _OWN:
            continue
        p = folder / rel
        if rel not in listed or p.is_symlink() or sums.get(rel) != _sha256(p):
            found.append(rel)
    for rel in dirs:
        if rel.startswith(".hmpnm-probe-"):
            continue
        if not any(f.startswith(rel + "/") for f in listed):
            found.append(rel)
    return sorted(found)


def foreign_entries(folder: Path) -> list[str]:
    """What in the hmpnm output ``folder`` hmpnm did not write (all of it without a
    marker): entries its marker does not list, links, listed files since changed."""
    marker = read_marker(folder)
    return _foreign(folder, marker if marker is not None else {"files": []})


def _is_empty(folder: Path) -> bool:
    """Nothing in ``folder`` but a lock file or another process's passing probe."""
    return all(
        p.name.startswith(".hmpnm-probe-") if p.is_dir() and not p.is_symlink()
        else p.name == LOCK_NAME and not p.is_symlink()
        for p in folder.iterdir()
    )  # fmt: skip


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
        empty = _is_empty(path)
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
            f"{what}: holds {foreign[0]!r}, which hmpnm did not write (or which changed "
            "since); move it away or name another folder"
        )
    return path


@contextlib.contextmanager
def holding(
    target: str | Path | None, command: str, *, overwrite: bool = False, resume: bool = False
) -> Iterator[Path | None]:
    """Hold ``target`` as the output of ``hmpnm COMMAND`` while the block runs: create
    it if new, lock it (:class:`hmpnm.io.lock.FolderBusy` if another process holds
    it), then check it under the lock as :func:`check_target` does.  A folder this
    created is removed again if the block fails and it is still empty.  Nested holds
    of one target in one process do nothing more."""
    if target is None:  # a job asked for no output folder
        yield None
        return
    target = Path(target)
    check_name(target, f"--out {target}")  # before any look at it (too long a name)
    if target.exists() and held(target):
        with folder_lock(target, command):
            yield target
        return
    check_target(target, command, overwrite=overwrite, resume=resume)  # before creating
    made: list[Path] = []  # the folders this process itself made, innermost first
    try:
        try:
            for p in reversed(_missing_parents(target)):
                Reaper.watch(p, only_if_empty=True)  # removed if this process dies
                try:
                    p.mkdir()
                except FileExistsError:  # another process made it: not ours to remove
                    Reaper.release(p)
                    continue
                apply_umask(p)
                made.insert(0, p)
        except OSError as exc:
            raise OutputError(f"cannot write {target}: {_describe(exc)}") from None
        with folder_lock(target, command):
            check_target(target, command, overwrite=overwrite, resume=resume)
            yield target
    except BaseException:
        for p in made:  # its own lock file went as it let go; anything else keeps it
            with contextlib.suppress(OSError):
                if not p.is_symlink():
                    p.rmdir()
        raise
    finally:
        for p in made:
            Reaper.release(p)


def _missing_parents(path: Path) -> list[Path]:
    """``path`` and those of its parents that do not exist yet, innermost first."""
    made = []
    while not path.exists() and not path.is_symlink() and path != path.parent:
        made.append(path)
        path = path.parent
    return made


def _write_marker(
    folder: Path, command: str, files: list[str], sha256: dict[str, str] | None = None
) -> None:
    from .._version import __version__

    data = {
        "command": command,
        "hmpnm_version": __version__,
        "pid": os.getpid(),
        "files": files,
        "sha256": sha256 or {},
    }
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


@contextlib.contextmanager
def replacing(target: str | Path, command: str, *, overwrite: bool = False) -> Iterator[Path]:
    """Hold ``target`` (:func:`holding`) and yield a fresh temporary folder beside it;
    on success that folder replaces ``target`` in one rename, after the target is
    checked once more: if it now holds anything hmpnm did not write, it is left as it
    is and the output is put beside it (an OutputError names both).  On any failure
    the temporary folder is removed and an OSError becomes a one-line OutputError."""
    target = Path(target)
    with holding(target, command, overwrite=overwrite):
        _remove_stale_temps(target)
        tmp: Path | None = None
        try:
            tmp = _fresh_sibling(target)
            apply_umask(tmp)
            _write_marker(tmp, command, [])
            yield tmp
            files = sorted(f for f in _entries(tmp)[0] if f not in _OWN)
            _write_marker(tmp, command, files, {f: _sha256(tmp / f) for f in files})
            _swap(tmp, target, command)
            Reaper.release(tmp)
            tmp = None
        except OSError as exc:
            where = exc.filename or target
            raise OutputError(f"cannot write {where}: {_describe(exc)}") from None
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)
                Reaper.release(tmp)


def _fresh_sibling(target: Path) -> Path:
    """A new private folder ``.NAME.tmp-XXXXXXXX`` beside ``target``, made only once the
    watcher knows it (so that a kill at any instant leaves none)."""
    for _ in range(100):
        tmp = target.with_name(f".{target.name}.tmp-{secrets.token_hex(4)}")
        Reaper.watch(tmp)
        try:
            tmp.mkdir(mode=0o700)
            return tmp
        except FileExistsError:
            Reaper.release(tmp)
    raise OutputError(f"cannot write beside {target}: no free temporary name")  # pragma: no cover


def _swap(tmp: Path, target: Path, command: str) -> None:
    """Put the finished ``tmp`` in the place of the held ``target``: checked in place
    (anything hmpnm did not write keeps the target as it is and puts the output
    beside it), then moved aside, checked once more for names that appeared
    meanwhile, and replaced; on any failure, a kill included, the target is put back."""
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    if target.is_symlink():  # --out named a link to a folder: replace the link only
        os.replace(target, old)
        os.replace(tmp, target)
        old.unlink()
        return
    marker = read_marker(target)
    if marker is None or marker["command"] != command:
        marker = {"files": []}
    foreign = _foreign(target, marker)
    seen = set().union(*_entries(target))
    if foreign:
        _refuse_swap(tmp, target, foreign[0])
    Reaper.watch_restore(old, target)
    os.replace(target, old)
    try:
        appeared = sorted(set().union(*_entries(old)) - seen - _OWN)
        if appeared:  # between the check and the move
            os.replace(old, target)
            _refuse_swap(tmp, target, appeared[0])
        os.replace(tmp, target)
    except BaseException:
        if old.is_dir() and not os.path.lexists(target):
            os.replace(old, target)
        raise
    finally:
        Reaper.release(old)
    shutil.rmtree(old, ignore_errors=True)


def _refuse_swap(tmp: Path, target: Path, name: str) -> None:
    aside = _aside(tmp, target)
    raise OutputError(
        f"--out {target}: {name!r} appeared in it while hmpnm wrote (hmpnm did not write "
        f"it), so it was left as it is; the output is in {aside}"
    )


def _aside(tmp: Path, target: Path) -> Path:
    """Move the finished ``tmp`` to a new visible name beside ``target``."""
    for k in range(1, 1000):
        aside = target.with_name(f"{target.name}.hmpnm-{os.getpid()}" + (f"-{k}" if k > 1 else ""))
        if not aside.exists() and not aside.is_symlink():
            os.rename(tmp, aside)
            return aside
    raise OutputError(f"--out {target}: no free name beside it for the output")  # pragma: no cover
