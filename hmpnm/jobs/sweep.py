"""Sweeps: many cases, in parallel, resumable, on this machine or a dask cluster.

Every finished case — run or failed — is one JSON row written atomically under
``OUT/rows/`` (named by case id and input hash) and then folded into
``OUT/results.csv``.  A sweep started again over the same folder skips the
cases it finds rows for (same id and same input hash), reruns a case whose
inputs changed, and never leaves a half row: a killed sweep loses at most the
cases that were still running.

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
import hashlib
import inspect
import json
import numbers
import os
import signal
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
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
    params = inspect.signature(run).parameters
    opts = {k: run_options.get(k, params[k].default) for k in RESULT_OPTIONS}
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
    """Worker initializer: end this process when the sweep that started it dies."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:  # pragma: no cover - not Linux
        pass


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
    }
    row.update({f"param:{k}": v for k, v in params.items()})
    try:
        result = run(case, **run_options)
        if run_dir is not None:
            result.write(run_dir, figures=write_figures, vtk=write_vtk)
        s = result.summary
        row["status"] = "ok"
        row["error"] = ""
        for key in ROW_FIELDS:
            row[key] = s[key]
        for key in NUMBER_FIELDS:
            row[key] = s["dimensionless"][key]
        row["wall_s"] = s["wall_time_s"]["total"]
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
    """
    _check_run_options(run_options)
    out = Path(out)
    (out / "rows").mkdir(parents=True, exist_ok=True)
    pairs = [(c, {}) if isinstance(c, Case) else c for c in cases]
    order = [c.case_id for c, _ in pairs]
    t0 = time.perf_counter()
    done = load_rows(out)
    todo = []
    skipped = 0
    overrides = {k: run_options.get(k) for k in RUN_OVERRIDES}
    for case, params in pairs:
        effective = with_overrides(case, **overrides)
        row = done.get(case.case_id)
        if row is not None and row.get("input_hash") == row_hash(effective, run_options):
            if row.get("status") == "ok" or not retry_failed:
                skipped += 1
                continue
        todo.append((effective, params))
    result = SweepResult(out=out, table=None, skipped=skipped)
    total = len(todo)

    def finish(row: dict[str, Any]) -> None:
        path = _row_path(out, row["case_id"], row["input_hash"])
        stale = [p for p in (out / "rows").glob(f"{row['case_id']}@*.json") if p != path]
        write_json(path, row)
        for p in stale:
            p.unlink(missing_ok=True)
        done[row["case_id"]] = row
        result.table = write_table(out, order, done)
        result.ran += 1
        if row["status"] != "ok":
            result.failed += 1
            result.failures.append((row["case_id"], row["error"]))
        if progress is not None:
            progress(result.ran, total, row)

    def job(case: Case, params: dict[str, Any]) -> tuple:
        run_dir = str(out / "runs" / case.case_id) if save_runs else None
        return (case, params, run_dir, run_options, write_vtk, write_figures)

    if total:
        if executor == "serial":
            for case, params in todo:
                finish(run_case_row(*job(case, params)))
        elif executor == "process":
            n = workers or os.cpu_count() or 1
            with cf.ProcessPoolExecutor(
                max_workers=min(n, total), initializer=_die_with_parent
            ) as pool:
                futures = [pool.submit(run_case_row, *job(c, p)) for c, p in todo]
                for fut in cf.as_completed(futures):
                    finish(fut.result())
        elif executor == "dask":
            _run_dask(todo, job, finish, scheduler, workers)
        else:
            raise CaseError(f"executor = {executor!r}: must be 'process', 'serial' or 'dask'")
    result.table = write_table(out, order)  # every row in the folder
    result.wall_s = time.perf_counter() - t0
    return result


def _run_dask(todo, job, finish, scheduler: str | None, workers: int | None) -> None:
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
    try:
        futures = [client.submit(run_case_row, *job(c, p), pure=False) for c, p in todo]
        for fut in as_completed(futures):
            finish(fut.result())
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


__all__ = ["SweepResult", "load_rows", "row_hash", "sweep"]
