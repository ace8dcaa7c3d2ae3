"""Property: whatever the output target and the case file, ``hmpnm run`` ends in
exit 0, 2 or 3; a refusal (2) is one stderr line and changes nothing; and no run
changes anything outside its target (a sandbox tree is compared before and after:
paths, sizes, mtimes, content hashes, link texts)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, Phase, event, given, settings
from hypothesis import strategies as st
from test_fuzz import _set_key, _small_case_text, edit

from hmpnm.cli import main
from hmpnm.testing.files import tree_changes, tree_snapshot

# Per kind of target (each kind is a test of its own, so every one is tried).
PROPERTY = settings(
    max_examples=int(os.environ.get("HMPNM_PROPERTY_EXAMPLES", "12")),
    deadline=None,
    derandomize=not os.environ.get("HMPNM_FUZZ_RANDOM"),
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.shrink],  # no slow "explain"
)

#: How the target is laid out before the run.
KINDS = [
    "new",
    "empty folder",
    "file",
    "folder with a user's file",
    "folder holding the case file",
    "earlier run",
    "link to an empty folder",
    "link to a folder with a user's file",
    "dangling link",
    "nested missing parents",
    "special",  # '.', '..' or ''
]
NAMES = st.one_of(
    st.sampled_from(["out", "with space", "ünïcødé π", "日本語 フォルダ", "x" * 300, "-1", "a.b"]),
    st.text(
        alphabet=st.characters(blacklist_categories=["Cs"], blacklist_characters="/\x00"),
        min_size=1,
        max_size=40,
    ).filter(lambda s: s not in (".", "..")),
)


def _inside(rel: str, target: str, created: list[str]) -> bool:
    """``rel`` is the target, under it, or one of the missing parents it needed."""
    return rel == target or rel.startswith(target + "/") or rel in created


def lay_out(box: Path, kind: str, name: str, special: str) -> tuple[str, str, list[str], Path]:
    """Make the target of ``kind`` in ``box/work``: (the --out text, the target path
    relative to ``box``, the missing parents a run may create, where the case file goes)."""
    work = box / "work"
    outside = box / "outside"
    (outside / "linked").mkdir(parents=True)
    (outside / "keep.txt").write_text("a user's file beside the sandbox\n")
    target = work / name
    created: list[str] = []
    case_file = work / "fz.toml"
    if kind == "special":
        return special, "", created, work / "fz.toml"  # never a target: must be refused
    if len(os.fsencode(name)) > 200 and kind not in ("new", "nested missing parents"):
        kind = "new"  # no file system holds it: only a new target can be named so
    if kind == "empty folder":
        target.mkdir()
    elif kind == "file":
        target.write_text("a user's file\n")
    elif kind == "folder with a user's file":
        target.mkdir()
        (target / "notes.txt").write_text("a user's notes\n")
    elif kind == "folder holding the case file":
        target.mkdir()
        case_file = target / "fz.toml"
    elif kind == "earlier run":
        code = main(
            [
                "run",
                str(work / "fz.toml"),
                "--out",
                str(target),
                "--quiet",
                "--no-vtk",
                "--no-figures",
            ]
        )
        assert code in (0, 3), code
    elif kind.startswith("link to"):
        if kind.endswith("user's file"):
            (outside / "linked" / "notes.txt").write_text("a user's notes\n")
        target.symlink_to(outside / "linked", target_is_directory=True)
    elif kind == "dangling link":
        target.symlink_to(outside / "missing")
    elif kind == "nested missing parents":
        target = work / "a b" / "ç" / name
        created = ["work/a b", "work/a b/ç"]
    return str(target.relative_to(work)), target.relative_to(box).as_posix(), created, case_file


@pytest.mark.parametrize("kind", KINDS)
@PROPERTY
@given(
    name=NAMES,
    special=st.sampled_from([".", "..", ""]),
    absolute=st.booleans(),
    overwrite=st.booleans(),
    edits=st.lists(edit, max_size=2),
)
def test_run_into_any_target_ends_0_2_or_3_and_changes_nothing_outside(
    capfd, monkeypatch, kind, name, special, absolute, overwrite, edits
):
    text = _small_case_text()
    for (section, key), value in edits:
        text = _set_key(text, section, key, value)
    box = Path(tempfile.mkdtemp(prefix="hmpnm-prop-"))
    try:
        work = box / "work"
        (box / "tmp").mkdir()
        work.mkdir()
        monkeypatch.chdir(work)
        monkeypatch.setenv("TMPDIR", str(box / "tmp"))
        monkeypatch.setattr(tempfile, "tempdir", None)
        (work / "fz.toml").write_text(_small_case_text())  # an earlier run's case
        out, target, created, case_file = lay_out(box, kind, name, special)
        case_file.write_text(text)
        capfd.readouterr()
        if absolute and out:
            out = str(work / out)
        argv = ["run", str(case_file), f"--out={out}", "--quiet", "--no-vtk", "--no-figures"]
        before = tree_snapshot(box)
        code = main([*argv, "--overwrite"] if overwrite else argv)
        err = capfd.readouterr().err
        diff = tree_changes(before, tree_snapshot(box))
        lines = [ln for ln in err.splitlines() if ln.strip()]
        event(f"exit {code}")
        assert code in (0, 2, 3), (code, err[-2000:])
        assert "Traceback" not in err, err[-2000:]
        if code == 2:
            assert len(lines) == 1, err
            assert diff == [], (diff, lines)
        else:
            assert target, (kind, special, code)  # '.', '..', '' are never a target
            outside = [d for d in diff if not _inside(d, target, created)]
            assert outside == [], (kind, out, outside)
            assert (box / target / "summary.json").is_file()
        assert list((box / "tmp").iterdir()) == []
    finally:
        shutil.rmtree(box, ignore_errors=True)


def test_property_checks_can_fail(tmp_path):
    """The sandbox comparison sees a changed, an added and a removed file."""
    (tmp_path / "a").write_text("1")
    (tmp_path / "b").write_text("2")
    before = tree_snapshot(tmp_path)
    (tmp_path / "a").write_text("3")
    (tmp_path / "b").unlink()
    (tmp_path / "c").mkdir()
    assert tree_changes(before, tree_snapshot(tmp_path)) == ["a", "b", "c"]
    assert not _inside("work/outx", "work/out", [])
    assert _inside("work/out/summary.json", "work/out", [])


@pytest.mark.parametrize("kind", KINDS)
def test_every_target_kind_is_laid_out(tmp_path, monkeypatch, kind):
    """Each kind of target exists as described before the run (the property's premise)."""
    box = tmp_path / "box"
    (box / "work").mkdir(parents=True)
    monkeypatch.chdir(box / "work")
    (box / "work" / "fz.toml").write_text(_small_case_text())
    out, target, _, _ = lay_out(box, kind, "t", ".")
    p = box / target
    expect = {
        "new": lambda: not p.exists() and not p.is_symlink(),
        "empty folder": lambda: p.is_dir() and not any(p.iterdir()),
        "file": lambda: p.is_file(),
        "folder with a user's file": lambda: (p / "notes.txt").is_file(),
        "folder holding the case file": lambda: p.is_dir() and not any(p.iterdir()),
        "earlier run": lambda: (p / "summary.json").is_file(),
        "link to an empty folder": lambda: p.is_symlink() and p.is_dir(),
        "link to a folder with a user's file": lambda: (
            p.is_symlink() and (p / "notes.txt").exists()
        ),
        "dangling link": lambda: p.is_symlink() and not p.exists(),
        "nested missing parents": lambda: not p.parent.exists(),
        "special": lambda: out == "." and target == "",
    }[kind]
    assert expect()
