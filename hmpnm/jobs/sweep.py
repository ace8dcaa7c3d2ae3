"""Sweeps: many cases, in parallel, resumable, on this machine or a dask cluster.

Every finished case — run or failed — is one JSON row written atomically under
``OUT/rows/`` (named by case id and input hash) and then folded into
``OUT/results.csv``.  A sweep started again over the same folder skips the
cases it finds rows for (same id and same input hash), reruns a case whose
inputs changed, and never leaves a half row: a killed sweep loses at most the
cases that were still running.

A sweep holds its folder while it runs (an OS lock, :func:`folder_lock`): a
second sweep on the same folder is refused, and a crashed one leaves no lock.
SIGINT or SIGTERM stops a sweep at once: queued cases are cancelled, running
workers terminated, every finished row kept and folded into results.csv, and
:class:`SweepInterrupted` raised.  Run folders are written beside their final
place and moved there together with their row, so ``runs/`` holds a folder
for a case only once its row is written.

A row's ``input_hash`` is :func:`row_hash`: the case's own hash
(:meth:`Case.input_hash`, kept in the row as ``case_hash`` and in the run's
summary.json as ``input_hash``) and the run options that change a result but are
passed beside the case (:data:`RESULT_OPTIONS`).  Options that cannot change a
result are left out (:data:`EXCLUDED_OPTIONS`, and the sweep's own keywords:
where and how it runs — ``workers``, ``executor``, ``scheduler`` — which outputs it
keeps — ``save_runs``, ``write_vtk``, ``write_figures`` — ``retry_failed`` and
``progress``).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import fcntl
import hashlib
import inspect
import json
import numbers
import os
import shutil
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..case import Case
from ..errors import CaseError, HmpnmError
from ..io.atomic import write_json, write_text
from .run import RUN_OVERRIDES, run, with_overrides

#: Summary fields copied into each row of results.csv.
ROW_FIELDS = (
    "backend",
    "flow_mode",
    "breakthrough",
    "events",
    "coupling_steps",
    "saturation_at_breakthrough",
    "P_max_Pa",
    "P_max_over_E",
    "max_displacement_m",
    "max_displacement_over_diameter",
    "deformation_threshold_m",
    "deformed",
    "fractured",
    "overlap_beyond_radius",
    "rearranged",
)
NUMBER_FIELDS = (
    "Fv_over_Fsk",
    "Fc_over_Fsk",
    "Pc_over_Pfrac",
    "Pv_over_Pfrac",
    "Ca",
    "M",
    "tau1",
    "regime",
)


#: run() keywords that change a result and are passed beside the case; a row's hash
#: covers them.  (The [run] settings of RUN_OVERRIDES are written into the case, so
#: its own input hash covers them.)  save_every chooses the steps kept as snapshots:
#: the fields and VTK series, and fidelity "auto"'s rigid check, are read from them.
RESULT_OPTIONS = ("conductance_tol", "refine_coupling", "backend_options", "save_every")
#: run() keywords left out of a row's hash, and why.
EXCLUDED_OPTIONS = {
    "progress": "a callback that only watches the run (the sweep reports its own progress)",
    "out": "where a run writes its files, not what it computes (the sweep sets run folders)",
}


_RUN_PARAMS = inspect.signature(run).parameters


def _canonical(value: Any) -> Any:
    """``value`` as plain JSON, equal for equal options (1 and 1.0, None and {} alike)."""
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    if value is None or isinstance(value, str | bool):
        return value
    if type(value).__name__ == "bool_":  # numpy's bool
        return bool(value)
    if isinstance(value, numbers.Real):
        return float(value)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return repr(value)


def result_options(run_options: Mapping[str, Any]) -> dict[str, Any]:
    """The result-changing options of ``run_options`` (:data:`RESULT_OPTIONS`), each
    given or at :func:`hmpnm.run`'s default, in canonical form."""
    opts = {k: run_options.get(k, _RUN_PARAMS[k].default) for k in RESULT_OPTIONS}
    if opts["backend_options"] is None:
        opts["backend_options"] = {}
    return _canonical(opts)


def row_hash(case: Case, run_options: Mapping[str, Any]) -> str:
    """The input hash of a sweep row: ``case`` (with its [run] overrides applied) and
    the options beside it that change a result.  Equal hashes, equal results."""
    data = {"case": case.input_hash(), "options": result_options(run_options)}
    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _check_run_options(run_options: Mapping[str, Any]) -> None:
    known = (*RUN_OVERRIDES, *RESULT_OPTIONS)
    unknown = sorted(set(run_options) - set(known))
    if unknown:
        raise CaseError(
            f"sweep: unknown run option(s) {', '.join(unknown)} (known: {', '.join(known)})"
        )


# ---------------------------------------------------------------------------------
# running one case (in a worker)
# ---------------------------------------------------------------------------------
def _die_with_parent() -> None:
    """End this process when the sweep that started it dies."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


def _worker_init() -> None:
    """Worker initializer: die with the sweep; leave SIGINT to it (a terminal's Ctrl-C
    reaches the whole process group, and the sweep stops its workers); take SIGTERM's
    default (the sweep's handler was forked along); close the forked copies of the
    sweep's folder locks, so that only the sweep itself holds them."""
    _die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    for fd in list(_HELD):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


def run_case_row(
    case: Case,
    params: dict[str, Any],
    run_dir: str | None,
    run_options: dict[str, Any],
    write_vtk: bool,
    write_figures: bool,
) -> dict[str, Any]:
    """Run one case and return its results row (a failure becomes a row too)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "case_id": case.case_id,
        "input_hash": row_hash(case, run_options),
        "case_hash": case.input_hash(),
        "valid": True,
        "validity_reasons": "",
    }
    row.update({f"param:{k}": v for k, v in params.items()})
    try:
        result = run(case, **run_options)
        if run_dir is not None:
            # The sweep owns runs/: a changed case replaces its earlier run folder.
            result.write(run_dir, figures=write_figures, vtk=write_vtk, overwrite=True)
        s = result.summary
        row["status"] = "ok"
        row["error"] = ""
        for key in ROW_FIELDS:
            row[key] = s[key]
        for key in NUMBER_FIELDS:
            row[key] = s["dimensionless"][key]
        row["coupling_every"] = s["coupling"]["every_events"]
        row["coupling_every_final"] = s.get("coupling_every_final")
        row["wall_s"] = s["wall_time_s"]["total"]
        # a result outside the model's validity (absent from older summaries: valid)
        row["valid"] = bool(s.get("valid", True))
        row["validity_reasons"] = "; ".join(map(str, s.get("validity_reasons") or ()))
        if "fidelity" in s:
            row["fidelity_backend"] = s["fidelity"]["backend"]
            row["fidelity_flow_mode"] = s["fidelity"]["flow_mode"]
            row["fidelity_reason"] = s["fidelity"]["reason"]
    except Exception as exc:
        row["status"] = "failed"
        row["error"] = f"{type(exc).__name__}: {exc}".replace("\n", " ")[:500]
        row["wall_s"] = time.perf_counter() - t0
    return row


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


# ---------------------------------------------------------------------------------
# holding a folder: the lock, what interrupted writes leave, signals
# ---------------------------------------------------------------------------------
#: The lock file of a sweep (or reproduction) folder: flock'ed by the process using
#: the folder and holding its pid.  The OS drops a flock when its process ends, however
#: it ends, so a crashed sweep leaves no lock that blocks.
LOCK_NAME = ".hmpnm.lock"
#: Lock files this process holds (their descriptors; a forked worker closes them).
_HELD: set[int] = set()


class FolderBusy(CaseError):
    """Another live hmpnm process is using the folder."""


def _holder(fd: int) -> str:
    """Who holds the lock of ``fd``: "sweep (pid N)" from the lock file."""
    for _ in range(50):  # the holder writes its pid just after taking the lock
        words = os.pread(fd, 200, 0).decode(errors="replace").split()
        if words:
            what = words[1] if len(words) > 1 else "process"
            return f"{what} (pid {words[0]})"
        time.sleep(0.01)
    return "process (pid unknown)"  # pragma: no cover


@contextlib.contextmanager
def folder_lock(folder: str | Path, what: str = "sweep") -> Iterator[Path]:
    """Hold ``folder`` for this process while the block runs (an exclusive flock on
    its lock file, which then holds this pid); raise :class:`FolderBusy` naming the
    holder's pid when another process holds it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderBusy(
                f"{folder} is in use by another hmpnm {_holder(fd)}; "
                "wait for it to end or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {what}\n".encode(), 0)
        _HELD.add(fd)
        yield path
    finally:
        _HELD.discard(fd)
        os.close(fd)


def _staged_dir(out: Path, case_id: str, digest: str) -> Path:
    """Where a worker writes a case's run folder; :func:`_move_into_place` moves it to
    ``runs/<case_id>`` when its row is recorded."""
    return out / "runs" / f".{case_id}.tmp-run-{digest}"


def _move_into_place(staged: Path, target: Path) -> None:
    if target.exists():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        if old.exists():
            shutil.rmtree(old)
        os.replace(target, old)
        os.replace(staged, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(staged, target)


def remove_leftovers(out: Path) -> None:
    """Delete what interrupted writes leave in a sweep folder: run folders being
    written or staged (``runs/.ID.tmp-*``), temporary files of atomic writes
    (``rows/.*``, ``.results.csv.*``).  A run folder caught mid-replacement
    (``runs/.ID.old-PID`` without ``runs/ID``) is put back.  Only for the holder of
    the folder's lock: another process's writes in progress look the same."""
    runs = out / "runs"
    for p in runs.iterdir() if runs.is_dir() else ():
        if not p.name.startswith("."):
            continue
        if ".old-" in p.name:
            target = runs / p.name[1:].rsplit(".old-", 1)[0]
            if not target.exists():
                os.replace(p, target)
                continue
        elif ".tmp-" not in p.name:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    rows = out / "rows"
    for p in rows.glob(".*") if rows.is_dir() else ():
        if p.is_file():
            p.unlink(missing_ok=True)
    for p in out.glob(".results.csv.*"):
        p.unlink(missing_ok=True)


class _Stop(BaseException):
    """Raised by the signal handler in the main thread: unwinds a sweep to its cleanup."""


class _Signals:
    """SIGINT and SIGTERM while a sweep runs.  The first one raises :class:`_Stop` in
    the main thread — while ``armed`` (running cases), at once; inside ``critical``
    (recording a row), when it ends — and otherwise, like every later one, is only
    noted in ``signum``.  Installed only from the main thread."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._armed = False
        self._raised = False
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, signal.SIG_DFL if old is None else old)

    def _handle(self, signum: int, frame: object) -> None:
        if self.signum is None:
            self.signum = signum
        self._stop_if_asked()

    def _stop_if_asked(self) -> None:
        if self._armed and self.signum is not None and not self._raised:
            self._raised = True
            raise _Stop

    @contextlib.contextmanager
    def armed(self) -> Iterator[None]:
        self._armed = True
        try:
            self._stop_if_asked()  # a signal before the cases started
            yield
        finally:
            self._armed = False

    @contextlib.contextmanager
    def critical(self) -> Iterator[None]:
        armed, self._armed = self._armed, False
        try:
            yield
        finally:
            self._armed = armed
        self._stop_if_asked()


def _row_path(out: Path, case_id: str, digest: str) -> Path:
    return out / "rows" / f"{case_id}@{digest}.json"


def load_rows(out: Path) -> dict[str, dict[str, Any]]:
    """Finished rows in a sweep folder, by case id (the newest one per id).

    A file counts only when its name is ``<case_id>@<input_hash>.json`` of the row it
    holds: a copied or renamed file, or a temporary file of an atomic write, is not a
    row of this folder.  Rows written before the validity fields existed load as valid.
    """
    rows: dict[str, tuple[float, dict[str, Any]]] = {}
    folder = out / "rows"
    if not folder.is_dir():
        return {}
    for path in folder.glob("*@*.json"):
        try:
            row = json.loads(path.read_text())
            mtime = path.stat().st_mtime
        except (OSError, json.JSONDecodeError):  # pragma: no cover - never half-written
            continue
        if not isinstance(row, dict):
            continue
        cid = row.get("case_id")
        if cid is None or path.name != f"{cid}@{row.get('input_hash')}.json":
            continue
        row.setdefault("valid", True)
        row.setdefault("validity_reasons", "")
        if cid not in rows or rows[cid][0] < mtime:
            rows[cid] = (mtime, row)
    return {cid: r for cid, (_, r) in rows.items()}


def table_order(rows: Iterable[str], first: Iterable[str] = ()) -> list[str]:
    """Case ids of a results table: ``first`` (this sweep's cases, in its order) that
    have a row, then every other row's id, sorted."""
    present = set(rows)
    head = [i for i in dict.fromkeys(first) if i in present]
    return head + sorted(present - set(head))


def write_table(
    out: Path, order: Iterable[str] = (), rows: dict[str, dict[str, Any]] | None = None
):
    """Fold every row of the folder into results.csv (atomically); return the table.

    The table holds every row in ``out``/rows — this sweep's cases first, in
    ``order``, then the rest sorted by id.  ``rows`` saves reading the folder again
    and must be its rows (the sweep keeps such a mirror while it holds the folder).
    """
    import pandas as pd

    rows = load_rows(out) if rows is None else rows
    table = pd.DataFrame([rows[i] for i in table_order(rows, order)])
    if len(table):
        table = table.set_index("case_id")
    write_text(out / "results.csv", table.to_csv())
    return table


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
    _check_run_options(run_options)
    if executor not in ("process", "serial", "dask"):
        raise CaseError(f"executor = {executor!r}: must be 'process', 'serial' or 'dask'")
    out = Path(out)
    pairs = [(c, {}) if isinstance(c, Case) else c for c in cases]
    order = [c.case_id for c, _ in pairs]
    t0 = time.perf_counter()
    with folder_lock(out, "sweep"), _Signals() as signals:
        (out / "rows").mkdir(parents=True, exist_ok=True)  # once held: rows/ means "in use"
        remove_leftovers(out)  # of a sweep killed here before
        done = load_rows(out)  # mirrors rows/ while this sweep holds the folder
        todo = []
        mine: dict[str, dict[str, Any]] = {}  # this sweep's rows: already done or run now
        overrides = {k: run_options.get(k) for k in RUN_OVERRIDES}
        for case, params in pairs:
            effective = with_overrides(case, **overrides)
            row = done.get(case.case_id)
            if row is not None and row.get("input_hash") == row_hash(effective, run_options):
                if row.get("status") == "ok" or not retry_failed:
                    mine[case.case_id] = row
                    continue
            todo.append((effective, params))
        skipped = len(mine)
        result = SweepResult(out=out, table=None, skipped=skipped)
        total = len(todo)
        # fold what is there: results.csv is the folder's rows from the start (and
        # pandas is imported before a signal might need a quick fold)
        result.table = write_table(out, order, done)

        def finish(row: dict[str, Any]) -> None:
            cid, digest = row["case_id"], row["input_hash"]
            staged = _staged_dir(out, cid, digest)
            if staged.is_dir():  # the run folder appears with its row
                _move_into_place(staged, out / "runs" / cid)
            path = _row_path(out, cid, digest)
            stale = [p for p in (out / "rows").glob(f"{cid}@*.json") if p != path]
            write_json(path, row)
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
            digest = row_hash(case, run_options)
            run_dir = str(_staged_dir(out, case.case_id, digest)) if save_runs else None
            return (case, params, run_dir, run_options, write_vtk, write_figures)

        try:
            try:
                with signals.armed():
                    if total and executor == "serial":
                        for case, params in todo:
                            row = run_case_row(*job(case, params))
                            with signals.critical():
                                finish(row)
                    elif total and executor == "process":
                        n = min(workers or os.cpu_count() or 1, total)
                        _run_pool(todo, job, finish, n, signals)
                    elif total:
                        _run_dask(todo, job, finish, scheduler, workers, signals)
            except _Stop:
                pass
        finally:  # signals are only noted from here on
            result.table = write_table(out, order)  # every row in the folder
            remove_leftovers(out)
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


def _stop_pool(pool: cf.ProcessPoolExecutor) -> None:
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


def _run_pool(todo, job, finish, n: int, signals: _Signals) -> None:
    """The cases on ``n`` worker processes.  On a stop (or a broken pool): cancel the
    queued cases, terminate the running ones, record the rows that had finished."""
    pool = cf.ProcessPoolExecutor(max_workers=n, initializer=_worker_init)
    futures: list[cf.Future] = []
    recorded: set[cf.Future] = set()
    try:
        futures = [pool.submit(run_case_row, *job(c, p)) for c, p in todo]
        for fut in cf.as_completed(futures):
            row = fut.result()
            with signals.critical():
                finish(row)
                recorded.add(fut)
    except BaseException:
        with signals.critical():
            _stop_pool(pool)
            for fut in futures:
                if fut in recorded or not fut.done() or fut.cancelled():
                    continue
                if fut.exception() is None:
                    finish(fut.result())
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _run_dask(todo, job, finish, scheduler: str | None, workers: int | None, signals) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise HmpnmError(
            "the dask executor needs dask.distributed: pip install 'hmpnm[dask]'"
        ) from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        )
        client = Client(cluster)
    else:
        client = Client(scheduler)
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
            client.close()
            if cluster is not None:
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
