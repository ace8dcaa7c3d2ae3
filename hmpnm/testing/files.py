"""A folder tree as data, to assert that a command changed nothing outside its target."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path


def tree_snapshot(root: Path) -> dict[str, tuple]:
    """Every path under ``root`` (links not followed): ("dir",), ("link", its text) or
    ("file", size in bytes, mtime in ns, SHA-256 of its bytes)."""
    out: dict[str, tuple] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in [*dirnames, *filenames]:
            p = Path(dirpath) / name
            rel = p.relative_to(root).as_posix()
            if p.is_symlink():
                out[rel] = ("link", os.readlink(p))
            elif p.is_dir():
                out[rel] = ("dir",)
            else:
                st = p.lstat()
                digest = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else ""
                out[rel] = ("file", st.st_size, st.st_mtime_ns, digest)
    return out


def tree_changes(before: dict[str, tuple], after: dict[str, tuple]) -> list[str]:
    """The paths added, removed or changed between two :func:`tree_snapshot`s."""
    return sorted(k for k in set(before) | set(after) if before.get(k) != after.get(k))
