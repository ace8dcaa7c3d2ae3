"""The installed (non-editable) package carries every module, template and data file.

README command 1 installs with ``pip install .``; a subpackage missing from
``[tool.setuptools] packages`` or a file outside the package-data globs only
shows there, never in the editable install the test suite runs on.
"""

from __future__ import annotations

import fnmatch
import tomllib
from pathlib import Path

from conftest import ROOT


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]


def _source_dir(package: str, package_dir: dict[str, str]) -> Path:
    if package in package_dir:
        return ROOT / package_dir[package]
    parent, _, leaf = package.rpartition(".")
    return _source_dir(parent, package_dir) / leaf


def test_packaging_lists_every_subpackage():
    cfg = _config()
    listed = set(cfg["packages"])
    found = {
        ".".join(p.parent.relative_to(ROOT).parts)
        for p in (ROOT / "hmpnm").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    assert found <= listed, f"not in [tool.setuptools] packages: {sorted(found - listed)}"
    for package in listed:
        assert (_source_dir(package, cfg["package-dir"]) / "__init__.py").is_file(), package


def test_packaging_data_globs_cover_every_shipped_file():
    cfg = _config()
    for package, globs in cfg["package-data"].items():
        src = _source_dir(package, cfg["package-dir"])
        files = [
            p.relative_to(src).as_posix()
            for p in src.rglob("*")
            if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
        ]
        assert files, f"{package}: no data files found under {src}"
        missed = [f for f in files if not any(fnmatch.fnmatch(f, g) for g in globs)]
        assert not missed, f"{package}: not matched by package-data {globs}: {missed}"
