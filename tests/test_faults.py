"""Environment faults and killed processes: one line and the right exit code, the
work that can go on going on, nothing left behind (issue 26)."""

from __future__ import annotations

import errno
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
# the compile child dies with its run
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


# ---------------------------------------------------------------------------------
# a full disk while a sweep writes a row, or while regime-map writes
# ---------------------------------------------------------------------------------
def _full_disk(monkeypatch, hit) -> None:
    """Writes to a path for which ``hit(path)`` holds write half their text and then
    fail as on a full disk (ENOSPC), the way a real full disk cuts a write short."""
    real = Path.write_text

    def write_text(self, data, *args, **kwargs):
        if hit(self):
            real(self, data[: len(data) // 2], *args, **kwargs)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
        return real(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", write_text)


def _tree(folder: Path) -> dict[str, bytes | None]:
    """Every entry under ``folder`` with a file's bytes (None for a folder)."""
    return {
        p.relative_to(folder).as_posix(): (None if p.is_dir() else p.read_bytes())
        for p in sorted(folder.rglob("*"))
    }


def _sweep_argv(out: Path, *cases: str) -> list[str]:
    return ["sweep", *cases, "--set", "network.n=8", "--executor", "serial",
            "--out", str(out), "--quiet"]  # fmt: skip


def test_a_full_disk_at_a_new_sweeps_first_row_is_one_line_and_leaves_no_folder(
    tmp_path, monkeypatch, capsys
):
    from hmpnm.cli import main

    _full_disk(monkeypatch, lambda p: p.parent.name == "rows")
    out = tmp_path / "sweep"
    code = main(_sweep_argv(out, "S17"))
    line = _one_line(capsys.readouterr().err)
    assert code == 1
    assert "No space left on device" in line and str(out / "rows") in line, line
    assert list(tmp_path.iterdir()) == []  # no skeleton, no temporary file


def test_a_full_disk_while_a_resumed_sweep_writes_keeps_its_rows_whole(
    tmp_path, monkeypatch, capsys
):
    from hmpnm.cli import main

    out = tmp_path / "sweep"
    assert main(_sweep_argv(out, "S17")) == 0
    before = _tree(out)
    capsys.readouterr()
    _full_disk(monkeypatch, lambda p: p.parent.name == "rows")
    code = main(_sweep_argv(out, "S17", "S3"))
    line = _one_line(capsys.readouterr().err)
    assert code == 1 and "No space left on device" in line, line
    # the earlier row, its run and results.csv as they were; no half row, no staged run
    assert _tree(out) == before


def test_a_full_disk_while_regime_map_writes_is_one_line_and_no_file(tmp_path, monkeypatch, capsys):
    from matplotlib.figure import Figure

    from hmpnm.cli import main

    real = Figure.savefig

    def savefig(self, fname, *args, **kwargs):
        real(self, fname, *args, **kwargs)
        with open(fname, "r+b") as f:  # cut short, as a full disk does
            f.truncate(100)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(fname))

    monkeypatch.setattr(Figure, "savefig", savefig)
    code = main(["regime-map", "S1", "S17", "--out", str(tmp_path / "map.png")])
    line = _one_line(capsys.readouterr().err)
    assert code == 1 and "No space left on device" in line, line
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------
# damaged sweep folders on resume
# ---------------------------------------------------------------------------------
@pytest.mark.parametrize("part", ["rows", "runs", "results.csv"])
def test_a_damaged_sweep_folder_is_refused_in_one_line_and_nothing_is_deleted(
    tmp_path, capsys, part
):
    from hmpnm.cli import main

    out = tmp_path / "sweep"
    assert main(_sweep_argv(out, "S17")) == 0
    capsys.readouterr()
    damaged = out / part
    if damaged.is_dir():  # a folder of the sweep's becomes a file of the user's
        os.rename(damaged, tmp_path / "moved")
        damaged.write_text("not a folder\n")
    else:  # results.csv becomes a folder holding a user's file
        damaged.unlink()
        damaged.mkdir()
        (damaged / "mine.txt").write_text("keep me\n")
    before = _tree(tmp_path)
    code = main(_sweep_argv(out, "S17", "S3"))
    line = _one_line(capsys.readouterr().err)
    assert code == 2 and part in line and str(out) in line, line
    assert _tree(tmp_path) == before


# ---------------------------------------------------------------------------------
# an unreachable scheduler is refused before the folder is made
# ---------------------------------------------------------------------------------
def test_an_unreachable_scheduler_leaves_no_folder(tmp_path, capsys):
    import socket

    from hmpnm.cli import main

    pytest.importorskip("dask.distributed")
    # a port bound on the loopback and never listened on: every connect is refused
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as held:
        held.bind(("127.0.0.1", 0))
        port = held.getsockname()[1]
        out = tmp_path / "sweep"
        code = main(["sweep", "S17", "--set", "network.n=8", "--out", str(out), "--quiet",
                     "--scheduler", f"tcp://127.0.0.1:{port}"])  # fmt: skip
    line = _one_line(capsys.readouterr().err)
    assert code == 1 and "cannot reach the dask scheduler" in line, line
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------
# a killed sweep worker fails its case; the sweep goes on
# ---------------------------------------------------------------------------------
def _cpu_s(pid: int) -> float:
    """CPU time (user + system, s) a process has used, from /proc."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_a_killed_sweep_worker_fails_its_case_and_the_sweep_goes_on(tmp_path):
    import pandas as pd

    out = tmp_path / "sweep"
    sweep = _hmpnm("sweep", "S17", "S3", "--set", "network.n=30", "--workers", "1",
                   "--out", str(out), "--quiet")  # fmt: skip
    try:

        def busy_worker():
            table = _proc_table()
            mine = table.get(sweep.pid)
            for pid, (ppid, state, cmd) in table.items():
                # a forked worker has its sweep's command line; CPU time it has used
                # is the case's (it does nothing else)
                if ppid == sweep.pid and state != "Z" and mine and cmd == mine[2]:
                    if _cpu_s(pid) > 0.5:
                        return pid
            return None

        worker = _poll("a sweep worker inside its case", busy_worker, timeout=300)
        os.kill(worker, signal.SIGKILL)
        stdout, stderr = sweep.communicate(timeout=900)
    finally:
        if sweep.poll() is None:
            sweep.kill()
            sweep.communicate()
    assert "Traceback" not in stderr, stderr[-3000:]
    assert sweep.returncode == 11, (sweep.returncode, stdout[-2000:], stderr[-2000:])
    table = pd.read_csv(out / "results.csv", index_col="case_id")
    assert set(table.index) == {"S17", "S3"}
    # one worker: the first case (S17) is the one it ran
    assert table.loc["S17", "status"] == "failed"
    assert table.loc["S17", "error"] == "worker killed by signal 9 (SIGKILL)"
    assert table.loc["S3", "status"] == "ok"
    assert "failed S17: worker killed by signal 9" in stdout
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["S3"]  # no run, no temp
    assert not [p for p in (out / "rows").iterdir() if p.name.startswith(".")]


# ---------------------------------------------------------------------------------
# too little memory for the network
# ---------------------------------------------------------------------------------
def _limit_memory(gigabytes: float):
    import resource

    def limit():
        size = int(gigabytes * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (size, size))

    return limit


def test_n_2000_under_a_4_gb_limit_is_one_line_naming_memory_and_nothing_left(tmp_path):
    out = tmp_path / "run"
    run = _hmpnm("run", "S17", "--set", "network.n=2000", "--out", str(out), "--quiet",
                 preexec_fn=_limit_memory(4))  # fmt: skip
    try:
        _, stderr = run.communicate(timeout=900)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    line = _one_line(stderr)
    assert run.returncode == 1, (run.returncode, stderr[-2000:])
    assert "OutOfMemory" in line and "memory" in line and "RLIMIT_AS" in line, line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "failure",
    [
        SystemError("gstrf was called with invalid arguments"),
        RuntimeError("SUPERLU_MALLOC fails for buf in intCalloc() at line 173"),
        MemoryError(),
    ],
    ids=["gstrf", "superlu-malloc", "MemoryError"],
)
def test_a_failed_allocation_in_the_factorization_is_one_line_and_nothing_left(
    tmp_path, monkeypatch, capsys, failure
):
    import scipy.sparse.linalg as spla

    from hmpnm.cli import main

    def splu(*args, **kwargs):  # what SuperLU raises when it cannot allocate
        raise failure

    monkeypatch.setattr(spla, "splu", splu)
    monkeypatch.setenv("HMPNM_COMPILE_AHEAD", "0")
    code = main(["run", "S17", "--set", "network.n=8", "--out", str(tmp_path / "run"), "--quiet"])
    line = _one_line(capsys.readouterr().err)
    assert code == 1 and "OutOfMemory" in line and "out of memory" in line, line
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------
# numba's cache cannot be written where it is asked to be, or anywhere
# ---------------------------------------------------------------------------------
def test_a_numba_cache_dir_that_cannot_be_written_is_one_line_not_a_silent_fallback(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("a file, so no folder can be made under it (even by root)\n")
    cache = blocker / "numba-cache"
    out = tmp_path / "run"
    run = _hmpnm("run", "S17", "--set", "network.n=8", "--out", str(out), "--quiet",
                 env=_env(NUMBA_CACHE_DIR=str(cache)))  # fmt: skip
    _, stderr = run.communicate(timeout=600)
    line = _one_line(stderr)
    # numba itself would cache beside the package instead and say nothing
    assert run.returncode == 1, (run.returncode, stderr[-2000:])
    assert f"NUMBA_CACHE_DIR={cache}" in line and "instead" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_no_writable_numba_cache_anywhere_is_one_line_not_a_traceback(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("no folder under this\n")
    # numba's own locator list, down to the user-wide cache, which cannot be made
    env = _env(
        NUMBA_CACHE_LOCATOR_CLASSES="UserWideCacheLocator",
        XDG_CACHE_HOME=str(blocker / "cache"),
    )
    env.pop("NUMBA_CACHE_DIR", None)
    run = _hmpnm("sweep", "S17", "--set", "network.n=8", "--out", str(tmp_path / "sweep"),
                 "--quiet", env=env)  # fmt: skip
    _, stderr = run.communicate(timeout=600)
    line = _one_line(stderr)  # numba: RuntimeError: cannot cache function '_symbolic'
    assert run.returncode == 1, (run.returncode, stderr[-2000:])
    assert "CacheUnavailable" in line and str(blocker / "cache") in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]
