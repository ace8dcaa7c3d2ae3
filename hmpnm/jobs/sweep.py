"""Sweeps: many cases, in parallel, resumable, on this machine or a dask cluster.

Every finished case — run or failed — is one JSON row written atomically under
``OUT/rows/`` (named by case id and input hash) and then folded into
``OUT/results.csv``.  A sweep started again over the same folder skips the
cases it finds rows for (same id and same input hash), reruns a case whose
inputs changed, and never leaves a half row: a killed sweep loses at most the
cases that were still running.

A sweep holds its folder while it runs (an OS lock, :func:`holding`): a
second sweep on the same folder is refused, and a crashed one leaves no lock.
SIGINT or SIGTERM stops a sweep at once: queued cases are cancelled, running
workers terminated, every finished row kept and folded into results.csv, and
:class:`SweepInterrupted` raised.  A worker process that dies (killed, crashed)
fails only the case it ran, a row naming the signal, and the sweep goes on in a new
pool (:mod:`hmpnm.jobs.pool`).  Run folders are written beside their final
place and moved there together with their row, so ``runs/`` holds a folder
for a case only once its row is written.

A row's ``input_hash`` is :func:`row_hash`, the run's summary.json ``input_hash``
(:mod:`hmpnm.jobs.provenance`): the case's own hash (:meth:`Case.input_hash`, kept
as ``case_hash`` in the row and the summary) and the run options that change a
result but are passed beside the case (:data:`RESULT_OPTIONS`; of the backend options, the share
the case's backend reads, with the defaults this install decides filled in — the
contact backend's factorization — for a case of fixed fidelity; an ``auto`` case
hashes the options as given).  Options that cannot change a
result are left out (:data:`EXCLUDED_OPTIONS`, and the sweep's own keywords:
where and how it runs — ``workers``, ``executor``, ``scheduler`` — which outputs it
keeps — ``save_runs``, ``write_vtk``, ``write_figures`` — ``retry_failed`` and
``progress``).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..case import Case
from ..case.schema import PORT_RANGE, WORKERS_RANGE
from ..errors import CaseError, HmpnmError
from ..io.atomic import write_json
from ..io.lock import FolderBusy, folder_lock
from ..io.outdir import check_target, claim, holding
from .faults import check_layout, drop_skeleton, write_error
from .folder import (
    Stop,
    SweepSignals,
    check_no_links,
    move_into_place,
    remove_leftovers,
    staged_dir,
)
from .pool import run_pool
from .rows import check_run_options, load_rows, row_hash, row_path, run_case_row, write_table
from .run import RUN_OVERRIDES, with_overrides


# ---------------------------------------------------------------------------------
# the sweep
# ---------------------------------------------------------------------------------
@dataclass
class SweepResult:
    """What a sweep did: the results table and counts."""

    out: Path
    table: Any  # pandas.DataFrame
    ran: int = 0
    skipped: int = 0
    failed: int = 0
    wall_s: float = 0.0
    failures: list[tuple[str, str]] = field(default_factory=list)
    #: this sweep's cases (run now or already done) whose result is outside the
    #: model's validity (row ``valid`` false), and their reasons
    invalid: int = 0
    outside_validity: list[tuple[str, str]] = field(default_factory=list)


class SweepInterrupted(KeyboardInterrupt):
    """A sweep stopped by SIGINT or SIGTERM (``signum``).  Every row finished before
    the stop is kept and folded into results.csv and no temporary file is left;
    ``result`` is what the sweep did up to the stop, ``total`` its number of cases.
    (A KeyboardInterrupt, so that code catching Ctrl-C still does.)"""

    def __init__(self, signum: int, result: SweepResult, total: int):
        self.signum = signum
        self.result = result
        self.total = total
        super().__init__(
            f"sweep interrupted by {self.signal_name}: {self.finished} of {total} cases finished"
        )

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name

    @property
    def finished(self) -> int:
        """This sweep's cases with a row: run now (ok or failed) or already done."""
        return self.result.ran + self.result.skipped

    def describe(self) -> str:
        """One line: the signal, how many cases finished, where their rows are."""
        r = self.result
        return (
            f"sweep interrupted by {self.signal_name}: {self.finished} of {self.total} cases "
            f"finished ({r.ran} run now, {r.skipped} already done); their rows are kept "
            f"and folded into {(r.out / 'results.csv').resolve()}"
        )


def sweep(
    cases: Sequence[tuple[Case, dict[str, Any]]] | Sequence[Case],
    out: str | Path,
    *,
    workers: int | None = None,
    executor: str = "process",
    scheduler: str | None = None,
    retry_failed: bool = False,
    save_runs: bool = True,
    write_vtk: bool = False,
    write_figures: bool = False,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    **run_options: Any,
) -> SweepResult:
    """Run every case not yet done in ``out``; return the results table.

    executor: "process" (``workers`` processes on this machine, default one per
    core), "serial", or "dask" (a dask.distributed cluster at ``scheduler``, or
    a local one on the loopback interface).  run_options go to :func:`hmpnm.run`
    (backend, flow_mode, coupling_every, conductance_tol, …).

    Raises :class:`FolderBusy` when another process holds ``out``, and
    :class:`SweepInterrupted` after SIGINT or SIGTERM (rows kept, table folded).
    """
    check_run_options(run_options)
    if executor not in ("process", "serial", "dask"):
        raise CaseError(f"executor = {executor!r}: must be 'process', 'serial' or 'dask'")
    if workers is not None and (isinstance(workers, bool) or not WORKERS_RANGE.admits(workers)):
        raise CaseError(f"workers = {workers!r}: allowed range is {WORKERS_RANGE}")
    if scheduler is not None:
        check_scheduler_address(scheduler)
    out = Path(out)
    pairs = [(c, {}) if isinstance(c, Case) else c for c in cases]
    # Every case with the [run] overrides, before anything is written: a bad
    # override is refused with the folder untouched.
    overrides = {k: run_options.get(k) for k in RUN_OVERRIDES}
    effective = {c.case_id: with_overrides(c, **overrides) for c, _ in pairs}
    # each row's input hash, once (a misspelt backend option is refused here, with
    # the folder untouched)
    digests = {cid: row_hash(c, run_options) for cid, c in effective.items()}
    # A new or empty folder, or an earlier sweep's (resumed); never a folder of
    # anything else (checked again, and held, once the scheduler answered).
    check_target(out, "sweep", resume=True)
    check_layout(out)
    fresh = not os.path.lexists(out)  # this sweep makes the folder
    # a scheduler out of reach is refused before the folder is touched
    client = connect(scheduler) if executor == "dask" and scheduler is not None else None
    order = [c.case_id for c, _ in pairs]
    t0 = time.perf_counter()
    with holding(out, "sweep", resume=True), SweepSignals() as signals:
        check_no_links(out)
        try:
            claim(out, "sweep")
            (out / "rows").mkdir(parents=True, exist_ok=True)  # held: rows/ means "in use"
        except OSError as exc:  # a full disk: nothing of this sweep stays
            if fresh:
                drop_skeleton(out)
            raise write_error(exc, out) from None
        except HmpnmError:
            if fresh:
                drop_skeleton(out)
            raise
        remove_leftovers(out)  # of a sweep killed here before
        done = load_rows(out)  # mirrors rows/ while this sweep holds the folder
        todo = []
        mine: dict[str, dict[str, Any]] = {}  # this sweep's rows: already done or run now
        for case, params in pairs:
            row = done.get(case.case_id)
            digest = digests[case.case_id]
            if row is not None and row.get("input_hash") == digest:
                if row.get("status") == "ok" or not retry_failed:
                    mine[case.case_id] = row
                    continue
            todo.append((effective[case.case_id], params))
        skipped = len(mine)
        result = SweepResult(out=out, table=None, skipped=skipped)
        total = len(todo)

        def finish(row: dict[str, Any]) -> None:
            cid, digest = row["case_id"], row["input_hash"]
            staged = staged_dir(out, cid, digest)
            moved = staged.is_dir()
            if moved:  # the run folder appears with its row
                try:
                    move_into_place(staged, out / "runs" / cid)
                except CaseError as exc:  # a user's file in the earlier one: kept
                    shutil.rmtree(staged, ignore_errors=True)
                    row, moved = {**row, "status": "failed", "error": str(exc)}, False
            path = row_path(out, cid, digest)
            stale = [p for p in (out / "rows").glob(f"{cid}@*.json") if p != path]
            try:
                write_json(path, row)
            except OSError:  # no row (a full disk): its run goes back to be cleaned up
                if moved:
                    os.replace(out / "runs" / cid, staged)
                raise
            for p in stale:
                p.unlink(missing_ok=True)
            done[cid] = mine[cid] = row
            result.table = write_table(out, order, done)
            result.ran += 1
            if row["status"] != "ok":
                result.failed += 1
                result.failures.append((cid, row["error"]))
            if progress is not None:
                progress(result.ran, total, row)

        def job(case: Case, params: dict[str, Any]) -> tuple:
            digest = digests[case.case_id]
            run_dir = str(staged_dir(out, case.case_id, digest)) if save_runs else None
            return (case, params, run_dir, run_options, write_vtk, write_figures, digest)

        failed = False  # a write failed (full disk, lost permission)
        try:
            try:
                # fold what is there: results.csv is the folder's rows from the start
                # (and pandas is imported before a signal might need a quick fold)
                result.table = write_table(out, order, done)
                with signals.armed():
                    if total and executor == "serial":
                        for case, params in todo:
                            row = run_case_row(*job(case, params))
                            with signals.critical():
                                finish(row)
                    elif total and executor == "process":
                        n = min(workers or os.cpu_count() or 1, total)
                        run_pool(todo, job, finish, n, signals)
                    elif total:
                        _run_dask(todo, job, finish, client, workers, signals)
            except Stop:
                pass
        except OSError as exc:
            failed = True
            raise write_error(exc, out) from None
        finally:  # signals are only noted from here on
            if client is not None:
                client.close()
            try:
                result.table = write_table(out, order)  # every row in the folder
            except OSError as exc:
                if not failed:  # else the first error is the one to report
                    failed = True
                    raise write_error(exc, out) from None
            finally:
                remove_leftovers(out)
                if failed and fresh:
                    drop_skeleton(out)
            result.outside_validity = [
                (cid, str(r.get("validity_reasons", "")))
                for cid, r in mine.items()
                if r.get("status") == "ok" and not r.get("valid", True)
            ]
            result.invalid = len(result.outside_validity)
            result.wall_s = time.perf_counter() - t0
    if signals.signum is not None:
        raise SweepInterrupted(signals.signum, result, len(order))
    return result


def check_scheduler_address(address: str) -> str:
    """A dask scheduler address must be ``scheme://host:port`` (tcp, tls, inproc…)."""
    import re

    if not re.fullmatch(r"[a-z][a-z0-9+.-]*://[^\s/]+:\d{1,5}", address):
        raise CaseError(f"--scheduler {address!r}: expected an address like tcp://host:8786")
    port = int(address.rsplit(":", 1)[1])
    if not PORT_RANGE.admits(port):
        raise CaseError(f"--scheduler {address!r}: port {port}: allowed range is {PORT_RANGE}")
    return address


def _dask():
    try:
        import dask.distributed
    except ImportError:
        raise HmpnmError(
            "the dask executor needs dask.distributed: pip install 'hmpnm[dask]'"
        ) from None
    return dask.distributed


def connect(scheduler: str):
    """A dask client of the scheduler at ``scheduler`` (HmpnmError, one line, when it
    cannot be reached within 10 s)."""
    try:
        return _dask().Client(scheduler, timeout="10s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise HmpnmError(f"cannot reach the dask scheduler at {scheduler}: {exc}") from None


def _run_dask(todo, job, finish, client, workers: int | None, signals) -> None:
    """The cases on ``client``'s cluster (closed by the caller), or on a local cluster
    started and stopped here when ``client`` is None."""
    distributed = _dask()
    LocalCluster, Client, as_completed = (
        distributed.LocalCluster,
        distributed.Client,
        distributed.as_completed,
    )
    cluster = None
    if client is None:
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
        client = Client(cluster)
    futures = []
    try:
        futures = [client.submit(run_case_row, *job(c, p), pure=False) for c, p in todo]
        for fut in as_completed(futures):
            row = fut.result()
            with signals.critical():
                finish(row)
    except BaseException:
        with signals.critical(), contextlib.suppress(Exception):
            client.cancel(futures)
        raise
    finally:
        with signals.critical():
            if cluster is not None:
                client.close()
                cluster.close()


__all__ = [
    "FolderBusy",
    "SweepInterrupted",
    "SweepResult",
    "folder_lock",
    "load_rows",
    "row_hash",
    "sweep",
]
