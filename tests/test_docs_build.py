"""The manual (docs/, Sphinx): it builds without a warning, its API reference is
generated from the docstrings, and its pages cite only files that exist and carry
no measurement history (that lives in CHANGELOG.md and docs/data/)."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import ROOT

DOCS = ROOT / "docs"


def test_the_manual_builds_without_a_warning(tmp_path):
    out = tmp_path / "html"
    args = ["-W", "--keep-going", "-E", "-q", "-b", "html", str(DOCS), str(out)]
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    # The API reference is autodoc's, not a hand-written list: the objects are there.
    api = (out / "api.html").read_text()
    for name in ("hmpnm.run", "hmpnm.Case", "hmpnm.backends.Backend", "hmpnm.CaseError"):
        assert f'id="{name}"' in api, name
    # The command reference is the parser's own --help.
    cli = (out / "cli.html").read_text()
    assert "--coupling-every" in cli and "--scheduler" in cli


def _pages():
    return sorted(p for p in DOCS.glob("*.md"))


def test_every_file_a_page_cites_exists():
    cited = re.compile(r"((?:docs/)?data/[\w./-]+\.(?:csv|png|md|toml))")
    missing = []
    for page in [*_pages(), ROOT / "CHANGELOG.md"]:
        for path in cited.findall(page.read_text()):
            path = path.rstrip(".")
            where = ROOT / path if path.startswith("docs/") else None
            if where is None:  # data/... is the package's data/ or docs/data/
                where = ROOT / path if (ROOT / path).exists() else DOCS / path
            if not where.exists():
                missing.append(f"{page.name}: {path}")
    assert not missing, missing


def test_the_user_pages_carry_no_lab_history():
    # Commits, sessions and "measured on <date>" belong to CHANGELOG.md and the CSVs.
    history = re.compile(
        r"\b(?:session \d+|commit [0-9a-f]{7,40}|main [0-9a-f]{7,40}|20\d\d-\d\d-\d\d"
        r"|\d\d:\d\d(?:–\d\d:\d\d)? UTC|issue \d+)\b",
        re.IGNORECASE,
    )
    found = [
        f"{page.name}: {m.group(0)}"
        for page in _pages()
        for m in history.finditer(page.read_text())
    ]
    assert not found, found


def test_the_manual_never_calls_the_spring_model_exact():
    # spring is the paper's normal-only block-spring model, 35-178 % off the
    # converged DEM references (data/model_errors.csv): never "exact".
    exact = re.compile(
        r"exact[^.;:]{0,40}(?:spring|block-spring|Hertz chains)|spring[^.;:(]{0,30}exact",
        re.IGNORECASE,
    )
    found = [
        f"{page.name}: {' '.join(m.group(0).split())}"
        for page in _pages()
        for m in exact.finditer(page.read_text())
    ]
    assert not found, found
    # ...and the backends page says which backend is the default, and how far spring is.
    backends = (DOCS / "backends.md").read_text()
    assert "`contact` (**default** of `run` and `sweep`" in backends
    assert "35–130 % off" in backends
