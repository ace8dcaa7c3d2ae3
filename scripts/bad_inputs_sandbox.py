"""Running one try of scripts/bad_inputs.py in a sandbox and classifying it: a fresh
folder holding the working directory and TMPDIR, snapshotted (paths, sizes, mtimes,
content hashes, link texts) before and after."""

from __future__ import annotations

import contextlib
import dataclasses
import os
import shutil
import subprocess
import sys
import tempfile
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from hmpnm.testing.files import tree_changes, tree_snapshot

ROOT = Path(__file__).resolve().parent.parent


@dataclasses.dataclass
class Outcome:
    code: int | str
    outcome: str  # refused / accepted / skipped / FAIL
    line: str  # the stderr line (or the reason of a FAIL)


@contextlib.contextmanager
def _captured(cwd: Path, tmp: Path) -> Iterator[Path]:
    """Run in ``cwd`` with TMPDIR ``tmp`` and file descriptors 1 and 2 sent to files
    (so the output of child processes is caught too); yields the stderr file."""
    err_path = tmp.parent / "stderr.txt"
    out_path = tmp.parent / "stdout.txt"
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    saved_streams = sys.stdout, sys.stderr
    old_cwd, old_tmp = os.getcwd(), os.environ.get("TMPDIR")
    with open(out_path, "w") as out, open(err_path, "w") as err:
        os.dup2(out.fileno(), 1)
        os.dup2(err.fileno(), 2)
        sys.stdout, sys.stderr = out, err  # (a test runner may have replaced them)
        os.chdir(cwd)
        os.environ["TMPDIR"] = str(tmp)
        tempfile.tempdir = None
        try:
            yield err_path
        finally:
            out.flush()
            err.flush()
            sys.stdout, sys.stderr = saved_streams
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            os.chdir(old_cwd)
            if old_tmp is None:
                os.environ.pop("TMPDIR", None)
            else:
                os.environ["TMPDIR"] = old_tmp
            tempfile.tempdir = None


def run_in_process(argv: list[str], cwd: Path, tmp: Path) -> tuple[int | str, str]:
    from hmpnm.cli import main

    with _captured(cwd, tmp) as err_path:
        try:
            code: int | str = main(argv)
        except SystemExit as exc:  # argparse's --version, or a sys.exit inside
            code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:
            traceback.print_exc()
            code = "exception"
    return code, err_path.read_text(errors="replace")


def run_subprocess(argv: list[str], cwd: Path, tmp: Path) -> tuple[int | str, str]:
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONPATH": str(ROOT)}
    try:
        res = subprocess.run(
            [sys.executable, "-m", "hmpnm", *argv],
            cwd=cwd, env=env, capture_output=True, text=True, timeout=900,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return "timeout", ""
    return res.returncode, res.stderr


def run_trial(trial: Any, runner: Callable = run_in_process) -> Outcome:
    """Run ``trial`` in a fresh sandbox and classify what it did."""
    box = Path(tempfile.mkdtemp(prefix="hmpnm-bad-"))
    try:
        work, tmp = box / "work", box / "tmp"
        work.mkdir()
        tmp.mkdir()
        for name, text in trial.files.items():
            (work / name).write_text(text)
        argv = [w.replace("{T}", trial.target) for w in trial.argv]
        before = tree_snapshot(box)
        code, err = runner(argv, work, tmp)
        after = tree_snapshot(box)
        for extra in ("stderr.txt", "stdout.txt"):  # the capture's own files
            before.pop(extra, None)
            after.pop(extra, None)
        return classify(trial, code, err, tree_changes(before, after))
    finally:
        shutil.rmtree(box, ignore_errors=True)


def classify(trial: Any, code: int | str, err: str, diff: list[str]) -> Outcome:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    line = lines[0] if len(lines) == 1 else " | ".join(lines)[-300:]
    if "Traceback" in err:
        return Outcome(code, "FAIL", "traceback: " + " | ".join(lines[-2:])[-300:])
    if code == 2:
        if len(lines) != 1:
            return Outcome(code, "FAIL", f"{len(lines)} stderr lines: {line}")
        if diff:
            return Outcome(code, "FAIL", f"refused but changed {diff[:3]}: {line}")
        if not any(n and n in line for n in trial.needles):
            return Outcome(code, "FAIL", f"does not name {trial.name}: {line}")
        if trial.in_range:
            return Outcome(code, "FAIL", f"refused a value in range: {line}")
        return Outcome(code, "refused", line)
    if code in (0, 3):
        target = trial.target.rstrip("/")
        outside = [
            d for d in diff if not (d == f"work/{target}" or d.startswith(f"work/{target}/"))
        ]
        if trial.in_range is False:
            return Outcome(code, "FAIL", f"accepted a value outside the range: {line}")
        if outside:
            return Outcome(code, "FAIL", f"changed outside the target: {outside[:3]}")
        return Outcome(code, "accepted", line if code == 3 else "")
    return Outcome(code, "FAIL", f"exit {code}: {line}")
