"""Two hmpnm processes on one output folder: the second is refused while the first
holds it, and nothing of the first's (or of the user's) is lost.

The first process is caught inside its write phase by polling for its temporary
folder and frozen there (SIGSTOP) while the second runs, so the overlap is certain
rather than timed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from hmpnm.case import case_to_toml, paper
from hmpnm.io.lock import LOCK_NAME
from hmpnm.io.outdir import MARKER

HMPNM = [sys.executable, "-m", "hmpnm"]


def _case(tmp_path: Path, n: int = 6) -> Path:
    path = tmp_path / "small.toml"
    path.write_text(case_to_toml(paper("S17").replace(**{"network.n": n, "case_id": "small"})))
    return path


def _start(*argv: str, cwd: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [*HMPNM, *argv, "--quiet"],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        stdin=subprocess.DEVNULL,
        text=True,
    )


def _run(*argv: str, cwd: Path, quiet: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(
        [*HMPNM, *argv, *(["--quiet"] if quiet else [])],
        cwd=cwd,
        capture_output=True,
        stdin=subprocess.DEVNULL,
        text=True,
        timeout=600,
    )


def _poll(proc: subprocess.Popen, ready: Callable[[], bool], what: str) -> None:
    """Wait (polling every millisecond) until ``ready()``, then freeze ``proc``."""
    deadline = time.monotonic() + 600
    while not ready():
        assert proc.poll() is None, f"ended before {what}: {proc.communicate()}"
        assert time.monotonic() < deadline, f"never reached {what}"
        time.sleep(0.001)
    os.kill(proc.pid, signal.SIGSTOP)


def _writing(out: Path) -> Callable[[], bool]:
    """The target's temporary sibling exists: the process is in its write phase."""
    return lambda: any(out.parent.glob(f".{out.name}.tmp-*"))


def _finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    os.kill(proc.pid, signal.SIGCONT)
    stdout, stderr = proc.communicate(timeout=600)
    return proc.returncode, stdout, stderr


def _one_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


def _writer_pid(folder: Path) -> int:
    return json.loads((folder / MARKER).read_text())["pid"]


@pytest.mark.slow
def test_a_second_run_into_a_folder_a_run_is_writing_is_refused(tmp_path):
    case, out = _case(tmp_path), tmp_path / "T"
    first = _start("run", str(case), "--out", str(out), cwd=tmp_path)
    _poll(first, _writing(out), "the first run's write phase")
    second = _run("run", str(case), "--out", str(out), cwd=tmp_path)
    code, _, err = _finish(first)
    assert code == 0, err
    assert second.returncode == 2
    assert f"in use by another hmpnm run (pid {first.pid})" in _one_line(second.stderr)
    assert _writer_pid(out) == first.pid  # the first run's result, whole
    assert (out / "summary.json").is_file() and not (out / LOCK_NAME).exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["T", "small.toml"]


@pytest.mark.slow
def test_a_run_into_a_running_sweeps_folder_is_refused_and_the_sweep_keeps_its_rows(tmp_path):
    case, out = _case(tmp_path), tmp_path / "S"
    sweep = _start("sweep", str(case), "S1", "--set", "network.n=6", "--out", str(out),
                   "--workers", "1", cwd=tmp_path)  # fmt: skip
    _poll(sweep, lambda: any((out / "rows").glob("*.json")), "the sweep's first row")
    run = _run("run", str(case), "--out", str(out), "--overwrite", cwd=tmp_path)
    code, _, err = _finish(sweep)
    assert run.returncode == 2
    assert "hmpnm sweep" in _one_line(run.stderr)  # its marker, written under its lock
    assert code == 0, err
    assert len(list((out / "rows").glob("*.json"))) == 2
    assert (out / "results.csv").read_text().count("\n") == 3  # header and two rows
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["S1", "small"]


@pytest.mark.slow
def test_a_sweep_into_the_folder_a_run_is_writing_is_refused(tmp_path):
    case, out = _case(tmp_path), tmp_path / "T"
    first = _start("run", str(case), "--out", str(out), cwd=tmp_path)
    _poll(first, _writing(out), "the run's write phase")
    sweep = _run("sweep", str(case), "--out", str(out), cwd=tmp_path)
    code, _, err = _finish(first)
    assert sweep.returncode == 2
    assert f"in use by another hmpnm run (pid {first.pid})" in _one_line(sweep.stderr)
    assert code == 0, err
    assert _writer_pid(out) == first.pid and not (out / "rows").exists()


@pytest.mark.slow
def test_a_users_file_put_into_the_target_while_the_run_writes_is_kept(tmp_path):
    case, out = _case(tmp_path), tmp_path / "T"
    first = _start("run", str(case), "--out", str(out), cwd=tmp_path)
    _poll(first, _writing(out), "the run's write phase")
    (out / "notes.txt").write_text("mine")
    code, _, err = _finish(first)
    assert code == 1
    line = _one_line(err)
    assert "'notes.txt' appeared in it" in line
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "mine"
    aside = tmp_path / f"T.hmpnm-{first.pid}"  # the finished output, beside it
    assert str(aside) in line and (aside / "summary.json").is_file()
    assert _writer_pid(aside) == first.pid


# ---------------------------------------------------------------------------------
# every command that writes a folder takes the same lock
# ---------------------------------------------------------------------------------
_HOLD = """
import sys
from hmpnm.io.lock import folder_lock
with folder_lock(sys.argv[1], "holder"):
    print("held", flush=True)
    sys.stdin.read()
"""


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "CASE"],
        ["run", "CASE", "--seeds", "0-1"],
        ["sweep", "CASE"],
        ["compare", "CASE", "--backends", "rigid,spring"],
        ["render", "CASE", "--backend", "liggghts"],
        ["validate"],
        ["chart", "speed-accuracy"],
        ["reproduce"],
    ],
    ids=lambda a: " ".join(a),
)
def test_every_command_that_writes_a_folder_is_refused_while_another_holds_it(tmp_path, argv):
    case, out = _case(tmp_path), tmp_path / "T"
    out.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(out)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        argv = [str(case) if a == "CASE" else a for a in argv]
        res = _run(*argv, "--out", str(out), cwd=tmp_path, quiet=False)  # stderr is no tty
    finally:
        holder.communicate("", timeout=60)
    assert res.returncode == 2, res.stderr
    assert f"in use by another hmpnm holder (pid {holder.pid})" in _one_line(res.stderr)
    assert sorted(p.name for p in out.iterdir()) == []  # the holder's lock went with it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["T", "small.toml"]


def _gone(paths: Callable[[], list[Path]], what: str) -> None:
    deadline = time.monotonic() + 30
    while paths():
        assert time.monotonic() < deadline, f"{what} still there: {paths()}"
        time.sleep(0.005)


@pytest.mark.slow
def _listed(folder: Path, pattern: str) -> list[Path]:
    """The entries of ``folder`` matching ``pattern``; none once the folder is gone
    (the killed run's cleanup may remove it between two looks)."""
    try:
        return list(folder.glob(pattern))
    except FileNotFoundError:
        return []


def test_a_run_killed_in_its_write_phase_leaves_no_temporary_folder_and_no_target(tmp_path):
    case, out = _case(tmp_path), tmp_path / "new" / "T"
    first = _start("run", str(case), "--out", str(out), cwd=tmp_path)
    _poll(first, _writing(out), "the run's write phase")
    assert out.is_dir()  # held: created with its lock
    os.kill(first.pid, signal.SIGKILL)
    first.communicate(timeout=60)
    _gone(lambda: _listed(tmp_path / "new", ".T.tmp-*"), "the temporary folder")
    _gone(lambda: [p for p in (out, out.parent) if p.exists()], "the folders the run made")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["small.toml"]


@pytest.mark.slow
def test_a_run_killed_over_an_earlier_output_keeps_that_output_whole(tmp_path):
    case, out = _case(tmp_path), tmp_path / "T"
    assert _run("run", str(case), "--out", str(out), "--no-vtk", cwd=tmp_path).returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    second = _start("run", str(case), "--out", str(out), "--overwrite", cwd=tmp_path)
    _poll(second, _writing(out), "the second run's write phase")
    os.kill(second.pid, signal.SIGKILL)
    second.communicate(timeout=60)
    _gone(lambda: list(tmp_path.glob(".T.*")), "the temporary folder")
    _gone(lambda: [p for p in [out / LOCK_NAME] if p.exists()], "the killed run's lock file")
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
