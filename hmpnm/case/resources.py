"""Where the shipped data and DEM templates are.

Installed, they are the packages ``hmpnm.data`` and ``hmpnm.dem_templates``
(mapped from the source tree's ``data/`` and ``dem_templates/``).  Run from a
source checkout whose ``hmpnm/`` shadows the installed package, the top-level
folders are used directly.
"""

from __future__ import annotations

from functools import cache
from importlib import resources
from pathlib import Path


@cache
def _root(package: str, folder: str) -> Path:
    # A source checkout first: an editable install elsewhere maps the package to
    # *its* tree, which would pair this checkout's code with another's templates.
    top = Path(__file__).resolve().parents[2]
    if (top / "pyproject.toml").is_file() and (top / folder / "__init__.py").is_file():
        return top / folder
    return Path(str(resources.files(package)))


def data_path(name: str) -> Path:
    """Path of a shipped data file, e.g. ``data_path("cases/S17.toml")``."""
    return _root("hmpnm.data", "data") / name


def template_dir() -> Path:
    """The folder of the jinja2 DEM templates."""
    return _root("hmpnm.dem_templates", "dem_templates")
