"""What an output folder's marker and links can and cannot make hmpnm do: a forged or
damaged marker deletes nothing, a link inside a sweep folder is never followed, a
stale temporary folder that is not provably hmpnm's is left alone, and a run that
fails leaves neither its folder nor its lock behind."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from hmpnm.case import case_to_toml, paper
from hmpnm.cli import main
from hmpnm.io.lock import LOCK_NAME
from hmpnm.io.outdir import MARKER


def _case(tmp_path: Path) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(case_to_toml(paper("S17").replace(**{"network.n": 5, "case_id": "small"})))
    return path


def _tree(root: Path) -> dict[str, bytes | None]:
    return {
        p.relative_to(root).as_posix(): (None if p.is_dir() else p.read_bytes())
        for p in sorted(root.rglob("*"))
    }


def _refused(capsys, argv: list[str], needle: str) -> None:
    code = main([*argv, "--quiet"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    assert needle in lines[0], lines[0]


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory) -> Path:
    """A real run output (n = 5, rigid grains), to copy from."""
    root = tmp_path_factory.mktemp("earlier")
    assert main(["run", str(_case(root)), "--backend", "rigid", "--out", str(root / "T"),
                 "--quiet", "--no-figures"]) == 0  # fmt: skip
    return root / "T"


def test_overwrite_keeps_a_listed_file_whose_content_changed_since_hmpnm_wrote_it(
    tmp_path, capsys, earlier_run
):
    out = tmp_path / "T"
    _copy(earlier_run, out)
    (out / "summary.json").write_text("my own notes, saved over the summary")
    case = _case(tmp_path)
    before = _tree(tmp_path)
    needle = "holds 'summary.json', which hmpnm did not write (or which changed since)"
    _refused(capsys, ["run", str(case), "--out", str(out), "--overwrite"], needle)
    assert _tree(tmp_path) == before


def test_a_forged_marker_that_lists_a_users_file_does_not_let_overwrite_delete_it(
    tmp_path, capsys, earlier_run
):
    out = tmp_path / "T"
    out.mkdir()
    (out / "thesis.tex").write_text("three years of work")
    marker = json.loads((earlier_run / MARKER).read_text())
    marker["files"].append("thesis.tex")  # a marker copied in and edited by hand
    (out / MARKER).write_text(json.dumps(marker))
    case = _case(tmp_path)
    before = _tree(tmp_path)
    _refused(capsys, ["run", str(case), "--out", str(out), "--overwrite"], "'thesis.tex'")
    assert _tree(tmp_path) == before


@pytest.mark.parametrize(
    "marker",
    [
        {"command": "run", "files": 5},
        {"command": "run", "files": ["a", 3]},
        {"command": "run", "files": [], "pid": "abc"},
        {"command": 7, "files": []},
        ["run"],
    ],
    ids=["files=5", "files mixed", "pid=abc", "command=7", "a list"],
)
def test_a_damaged_marker_is_no_hmpnm_output_refused_in_one_line(tmp_path, capsys, marker):
    out = tmp_path / "T"
    out.mkdir()
    (out / MARKER).write_text(json.dumps(marker))
    (out / "summary.json").write_text("{}")
    case = _case(tmp_path)
    before = _tree(tmp_path)
    _refused(capsys, ["run", str(case), "--out", str(out), "--overwrite"],
             "holds no earlier `hmpnm run` output")  # fmt: skip
    assert _tree(tmp_path) == before


def test_a_stale_temporary_folder_whose_marker_pid_is_no_pid_is_left_alone(
    tmp_path, capsys, earlier_run
):
    stale = tmp_path / ".T.tmp-abcdefgh"
    stale.mkdir()
    (stale / MARKER).write_text(json.dumps({"command": "run", "files": [], "pid": "abc"}))
    (stale / "data.csv").write_text("not provably hmpnm's")
    dead = tmp_path / ".T.tmp-12345678"  # a killed hmpnm's: a valid marker, a gone pid
    _copy(earlier_run, dead)
    marker = json.loads((dead / MARKER).read_text())
    (dead / MARKER).write_text(json.dumps({**marker, "pid": 2**22 + 1}))  # above pid_max
    code = main(["run", str(_case(tmp_path)), "--backend", "rigid", "--out",
                 str(tmp_path / "T"), "--quiet", "--no-figures", "--no-vtk"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert (stale / "data.csv").read_text() == "not provably hmpnm's"
    assert not dead.exists()


def test_a_resumed_sweep_whose_runs_folder_is_a_link_touches_nothing_outside(tmp_path, capsys):
    case = _case(tmp_path)
    out = tmp_path / "S"
    assert main(["sweep", str(case), "--backend", "rigid", "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    outside = tmp_path / "elsewhere"
    (outside / ".small.old-99").mkdir(parents=True)  # looks like a run caught mid-rename
    (outside / ".small.tmp-run-1").write_text("mine")  # looks like a leftover
    (outside / "keep.txt").write_text("mine")
    import shutil

    shutil.rmtree(out / "runs")
    (out / "runs").symlink_to(outside, target_is_directory=True)
    before = _tree(tmp_path)
    _refused(capsys, ["sweep", str(case), "--backend", "spring", "--out", str(out)],
             "runs is a link; hmpnm does not follow links inside its folders")  # fmt: skip
    assert _tree(tmp_path) == before


def test_a_run_refused_after_its_folder_was_created_leaves_no_folder_and_no_lock(tmp_path, capsys):
    import hmpnm

    out = tmp_path / "new" / "T"
    case = paper("S17").replace(**{"network.n": 5, "network.pack": "random"})
    with pytest.raises(hmpnm.errors.CaseError, match="contact"):  # spring: the lattice only
        hmpnm.run(case, backend="spring", out=out)  # refused once the folder is held
    assert list(tmp_path.iterdir()) == []


def test_a_finished_run_leaves_no_lock_file(tmp_path, earlier_run):
    assert not (earlier_run / LOCK_NAME).exists()
    assert not list(earlier_run.parent.glob(".*"))


def _copy(src: Path, dst: Path) -> None:
    import shutil

    shutil.copytree(src, dst)


# ---------------------------------------------------------------------------------
# races a review found
# ---------------------------------------------------------------------------------
_HOLD = """
import sys
from pathlib import Path
from hmpnm.io.lock import folder_lock
Path(sys.argv[1]).mkdir()
with folder_lock(sys.argv[1], "holder"):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_a_refused_holder_never_removes_the_folder_or_lock_another_process_made(
    tmp_path, monkeypatch
):
    """Two processes start on one new --out: both saw it missing, the other made and
    locked it.  The refused one (FolderBusy) must not take the empty-looking folder
    and its lock file for its own leftovers."""
    import subprocess
    import sys

    from hmpnm.io import outdir
    from hmpnm.io.lock import FolderBusy

    out = tmp_path / "T"
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(out)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "held"
        monkeypatch.setattr(outdir, "_missing_parents", lambda path: [out])  # its stale view
        monkeypatch.setattr(outdir, "check_target", lambda *a, **k: out)
        with pytest.raises(FolderBusy), outdir.holding(out, "run"):
            pass
        assert (out / LOCK_NAME).read_text().split()[0] == str(holder.pid)
    finally:
        holder.communicate("", timeout=60)


def test_a_replacement_interrupted_after_moving_the_old_output_aside_puts_it_back(
    tmp_path, monkeypatch, earlier_run
):
    from hmpnm.io import outdir

    out = tmp_path / "T"
    _copy(earlier_run, out)
    before = _tree(out)
    calls = {"n": 0}
    entries = outdir._entries

    def interrupted(folder):
        calls["n"] += 1
        if folder.name.startswith(".T.old-"):
            raise KeyboardInterrupt  # Ctrl-C while the moved-aside output is listed
        return entries(folder)

    monkeypatch.setattr(outdir, "_entries", interrupted)
    with pytest.raises(KeyboardInterrupt), outdir.replacing(out, "run", overwrite=True) as tmp:
        (tmp / "summary.json").write_text("{}")
    assert _tree(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["T"]


def test_writing_one_target_leaves_another_targets_moved_aside_output_alone(
    tmp_path, capsys, earlier_run
):
    """A .S1.old-PID beside S2 (S1 being replaced by another process, or cut short)
    is not S2's to clean: writing S2 leaves it and the user's file in it."""
    old = tmp_path / ".S1.old-99"
    _copy(earlier_run, old)
    marker = json.loads((old / MARKER).read_text())
    (old / MARKER).write_text(json.dumps({**marker, "pid": 2**22 + 1}))  # a gone pid
    (old / "users_notes.txt").write_text("mine")
    code = main(["run", str(_case(tmp_path)), "--backend", "rigid", "--out",
                 str(tmp_path / "S2"), "--quiet", "--no-figures", "--no-vtk"])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert (old / "users_notes.txt").read_text() == "mine"


def test_one_watcher_per_process_whichever_threads_start_it():
    """Four threads sending their first line to the watcher at once start one watcher
    (a second one would remove, at exit, paths released to the first)."""
    import subprocess
    import sys

    code = """
import subprocess, threading
from hmpnm.io import reaper
started = []
real = subprocess.Popen
def popen(*a, **k):
    started.append(1)
    return real(*a, **k)
reaper.subprocess.Popen = popen
gate = threading.Barrier(4)
def go():
    gate.wait()
    reaper.Reaper.release(__import__("pathlib").Path("/nonexistent"))
    reaper.Reaper.watch(__import__("pathlib").Path("/nonexistent"))
threads = [threading.Thread(target=go) for _ in range(4)]
[t.start() for t in threads]; [t.join() for t in threads]
print(len(started))
"""
    for _ in range(5):
        res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert res.stdout.strip() == "1", res.stderr


def test_a_sweep_rerunning_a_case_keeps_a_users_file_in_its_run_folder(tmp_path, capsys):
    """A case whose inputs changed is run again; its earlier run folder holds a file
    the user put there.  The folder is kept as it is and the case's row is failed with
    the reason (the sweep goes on, exit 10 + 1); before, the folder was replaced."""
    case = _case(tmp_path)
    out = tmp_path / "S"
    assert main(["sweep", str(case), "--backend", "rigid", "--out", str(out), "--quiet"]) == 0
    (out / "runs" / "small" / "notes.txt").write_text("mine")
    before = _tree(out / "runs")
    code = main(["sweep", str(case), "--backend", "spring", "--out", str(out), "--quiet"])
    assert code == 11, capsys.readouterr().err
    assert _tree(out / "runs") == before
    row = json.loads(next((out / "rows").glob("small@*.json")).read_text())
    assert row["status"] == "failed" and "'notes.txt', which hmpnm did not write" in row["error"]
    assert not list((out / "runs").glob(".*"))  # the new run folder went, not left staged


def test_the_watcher_puts_back_an_output_moved_aside_when_its_process_dies(tmp_path):
    """A process killed between moving the old output aside and placing the new one:
    at the end of its pipe the watcher renames the old output back (only where the
    target is gone), removes the listed temporary folder, and leaves a released one."""
    import subprocess
    import sys

    from hmpnm.io import reaper

    def line(op: str, *paths: Path) -> bytes:
        raw = b"\0".join(os.fsencode(os.path.realpath(p)) for p in paths)
        return f"{op} {raw.hex()}\n".encode()

    old, target = tmp_path / ".T.old-1", tmp_path / "T"
    (old / "summary.json").parent.mkdir()
    (old / "summary.json").write_text("earlier")
    kept_old, kept = tmp_path / ".U.old-1", tmp_path / "U"  # its target is there again
    kept_old.mkdir()
    kept.mkdir()
    tmp, released = tmp_path / ".T.tmp-1", tmp_path / ".T.tmp-2"
    tmp.mkdir()
    released.mkdir()
    lines = [line("R", old, target), line("R", kept_old, kept), line("+", tmp),
             line("+", released), line("-", released)]  # fmt: skip
    watcher = subprocess.run(
        [sys.executable, "-S", "-c", reaper._WATCHER], input=b"".join(lines), timeout=60
    )  # the pipe ends without "done": the process it watched is gone
    assert watcher.returncode == 0
    assert (target / "summary.json").read_text() == "earlier" and not old.exists()
    assert kept_old.is_dir() and kept.is_dir()
    assert not tmp.exists() and released.is_dir()
