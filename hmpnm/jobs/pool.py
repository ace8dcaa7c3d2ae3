"""A sweep's cases on worker processes on this machine.

A worker that dies while it runs a case (killed, crashed, out of memory) breaks
the pool; the case it ran becomes a failed row naming the signal or exit status,
the cases finished before are recorded, and the cases not yet finished (queued, or
running in the workers the broken pool then terminates) go on in a new pool.  Each
worker notes in shared memory which case it runs, so the dead worker's case is known.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import shutil
import signal
import time
from collections.abc import Callable
from typing import Any

from ..errors import HmpnmError
from .folder import SweepSignals, worker_init
from .rows import failed_row, run_case_row

#: Pools broken in a row without a case finished or failed before the sweep gives up.
MAX_IDLE_BREAKS = 2
#: Breaks a case may be running through (in a worker terminated by the broken pool,
#: not the one that died) before it is failed instead of run again.
MAX_CASE_BREAKS = 2

# In a worker: the shared slots (pid running each case, and when it started).
_SLOTS: tuple[Any, Any] | None = None


def _init(pids: Any, starts: Any) -> None:
    global _SLOTS
    worker_init()
    _SLOTS = (pids, starts)


def _run_noted(index: int, *args: Any) -> dict[str, Any]:
    """:func:`run_case_row` in a worker, noting case ``index`` as running here (its
    pid, then minus it once the row is made and on its way back)."""
    pids, starts = _SLOTS
    starts[index] = time.time()
    pids[index] = os.getpid()
    row = run_case_row(*args)
    pids[index] = -os.getpid()
    return row


def stop_pool(pool: cf.ProcessPoolExecutor) -> None:
    """Stop ``pool`` now: its own thread cancels the queued cases; the workers are
    terminated (SIGTERM, SIGKILL after 1 s); that thread then marks the running cases
    broken and ends.  (Cancelling futures here instead races with it.)"""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    manager = getattr(pool, "_executor_manager_thread", None)
    pool.shutdown(wait=False, cancel_futures=True)  # forgets the processes and thread
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + 1.0
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(0.5)
    if manager is not None:
        manager.join(max(0.1, deadline - time.monotonic()))


def death(exitcode: int | None) -> str:
    """How a worker ended, in words: "killed by signal 9 (SIGKILL)", "exited with status 1"."""
    if exitcode is None:
        return "ended, status unknown"
    if exitcode < 0:
        try:
            name = f" ({signal.Signals(-exitcode).name})"
        except ValueError:
            name = ""
        return f"killed by signal {-exitcode}{name}"
    return f"exited with status {exitcode}"


def run_pool(
    todo: list[tuple[Any, dict[str, Any]]],
    job: Callable[..., tuple],
    finish: Callable[[dict[str, Any]], None],
    n: int,
    signals: SweepSignals,
) -> None:
    """The cases ``todo`` on ``n`` worker processes, each finished row to ``finish``.
    On a stop: cancel the queued cases, terminate the running ones, record the rows
    that had finished.  A broken pool: see the module's docstring."""
    pids = multiprocessing.RawArray("q", len(todo))
    starts = multiprocessing.RawArray("d", len(todo))
    pending = list(range(len(todo)))
    breaks = dict.fromkeys(pending, 0)
    idle = 0
    while pending:
        for i in pending:
            pids[i], starts[i] = 0, 0.0
        dead = _one_pool(todo, job, finish, min(n, len(pending)), signals, pending, (pids, starts))
        if dead is None:
            return
        procs, left = dead
        # the worker that died: every other one the broken pool terminated (SIGTERM)
        culprits = {pid for pid, p in procs.items() if p.exitcode not in (None, -signal.SIGTERM)}
        progress = len(left) < len(pending)
        pending = []
        for i in left:
            pid = pids[i]
            if pid > 0 and (pid in culprits or breaks[i] + 1 >= MAX_CASE_BREAKS):
                case, params = todo[i]
                how = death(procs[pid].exitcode if pid in procs else None)
                args = job(case, params)  # (case, params, run_dir, ..., digest)
                if args[2] is not None:  # a run folder it may have staged: no row, no run
                    shutil.rmtree(args[2], ignore_errors=True)
                row = failed_row(case, params, args[-1], f"worker {how}", time.time() - starts[i])
                with signals.critical():
                    finish(row)
                progress = True
                continue
            breaks[i] += pid > 0
            pending.append(i)
        idle = 0 if progress else idle + 1
        if idle >= MAX_IDLE_BREAKS:
            codes = ", ".join(death(p.exitcode) for p in procs.values())
            raise HmpnmError(
                f"the sweep's worker processes died {idle} times before finishing a case "
                f"(workers {codes})"
            )


def _one_pool(todo, job, finish, n, signals, pending, slots):
    """Run ``pending`` (indices of ``todo``) on one pool.  None when every one was
    recorded; after a broken pool, ({pid: Process} of its workers, the indices not
    recorded)."""
    pool = cf.ProcessPoolExecutor(max_workers=n, initializer=_init, initargs=slots)
    futures: dict[cf.Future, int] = {}
    recorded: set[cf.Future] = set()
    procs: dict[int, Any] = {}
    broken = False
    try:
        for i in pending:
            futures[pool.submit(_run_noted, i, *job(*todo[i]))] = i
        procs = dict(getattr(pool, "_processes", None) or {})
        for fut in cf.as_completed(futures):
            try:
                row = fut.result()
            except cf.process.BrokenProcessPool:
                broken = True
                break
            with signals.critical():
                finish(row)
                recorded.add(fut)
    except BaseException:
        with signals.critical():
            stop_pool(pool)
            for fut in futures:
                if fut in recorded or not fut.done() or fut.cancelled():
                    continue
                if fut.exception() is None:
                    finish(fut.result())
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
    if not broken:
        return None
    procs.update(getattr(pool, "_processes", None) or {})
    for p in procs.values():
        with contextlib.suppress(Exception):
            p.join(5.0)
    left = []
    with signals.critical():
        for fut, i in futures.items():
            if fut in recorded:
                continue
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                finish(fut.result())  # finished before the break
            else:
                left.append(i)
    return procs, left
