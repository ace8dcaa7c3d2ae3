"""Sphinx configuration of the hmpnm manual (``python -m sphinx -W -b html docs OUT``)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

from hmpnm import __version__  # noqa: E402

project = "hmpnm"
author = "hmpnm developers"
copyright = "hmpnm developers"
release = __version__
version = __version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "hmpnm_cli",
]
source_suffix = {".md": "markdown"}
root_doc = "index"
# docs/data holds the committed measurements (CSVs, figures), not pages.
exclude_patterns = ["_build", "_ext", "data"]
myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
# types beside the parameters a docstring describes; none listed for the rest
autodoc_typehints_description_target = "documented"
autodoc_default_options = {"members": True}
# numpy and friends appear in signatures; their objects are not documented here.
nitpicky = False

html_theme = "furo"
html_title = f"hmpnm {release}"
