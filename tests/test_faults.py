"""Environment faults and killed processes: one line and the right exit code, the
work that can go on going on, nothing left behind (issue 26)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _env(**changes: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(changes)
    return env


def _hmpnm(*args: str, env: dict[str, str] | None = None, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "hmpnm", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env or _env(),
        **kw,
    )


def _proc_table() -> dict[int, tuple[int, str, str]]:
    """{pid: (parent pid, state, command line)} of every process, from /proc."""
    table = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:  # gone meanwhile
            continue
        fields = stat.rsplit(")", 1)[1].split()
        table[int(entry)] = (int(fields[1]), fields[0], cmd)
    return table


def _alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper counts as dead)."""
    info = _proc_table().get(pid)
    return info is not None and info[1] != "Z"


def _poll(what: str, found, timeout: float, every: float = 0.05):
    """Call ``found()`` until it returns something true (returned), at most ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = found()
        if value:
            return value
        time.sleep(every)
    pytest.fail(f"not seen within {timeout} s: {what}")


def _one_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr[-2000:]
    return lines[0]


# ---------------------------------------------------------------------------------
# item 6: the compile child dies with its run
# ---------------------------------------------------------------------------------
def test_a_killed_run_takes_its_compile_child_with_it(tmp_path):
    # a cold numba cache: `hmpnm run` starts `python -m hmpnm.jobs.precompile`
    env = _env(NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    run = _hmpnm("run", "S17", "--set", "network.n=8", "--out", str(tmp_path / "o"),
                 "--quiet", env=env)  # fmt: skip
    child = None
    try:

        def compile_child():
            for pid, (ppid, state, cmd) in _proc_table().items():
                if ppid == run.pid and "hmpnm.jobs.precompile" in cmd and state != "Z":
                    return pid
            return None

        child = _poll("the compile child", compile_child, timeout=120)
        os.kill(run.pid, signal.SIGKILL)
        run.wait(timeout=30)
        # it compiles for some 30 s more unless it dies with its parent
        _poll("the compile child gone", lambda: not _alive(child), timeout=10)
    finally:
        for pid in (run.pid, child):
            if pid is not None and _alive(pid):
                os.kill(pid, signal.SIGKILL)
        run.communicate()
