"""Sweeps: many cases, in parallel, resumable, on this machine or a dask cluster.

Every finished case — run or failed — is one JSON row written atomically under
``OUT/rows/`` (named by case id and input hash) and then folded into
``OUT/results.csv``.  A sweep started again over the same folder skips the
cases it finds rows for (same id and same input hash), reruns a case whose
inputs changed, and never leaves a half row: a killed sweep loses at most the
cases that were still running.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import signal
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

from .case import _SECTIONS, Case, _match_field, case_from_file_data, load_case, read_toml
from .errors import CaseError, HmpnmError
from .io import write_json, write_text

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


# ---------------------------------------------------------------------------------
# building the list of cases
# ---------------------------------------------------------------------------------
def grid_cases(spec: str | Path | dict) -> list[tuple[Case, dict[str, Any]]]:
    """The cases of a grid spec: a base case and the cartesian product of values.

    A grid spec is TOML::

        base = "S17"             # a shipped case id or a case file (relative to the spec)
        id = "E-sweep"           # prefix of the case ids (default: the base's id)
        [set]                    # fixed changes, "section.key" with any unit suffix
        "network.n" = 20
        [grid]                   # one list per swept key
        "grains.effective_modulus_kPa" = [500, 5000, 50000]
        "network.seed" = [0, 1, 2]

    Returns (case, {key: value}) pairs; ids are ``<prefix>-g<NNN>``.
    """
    if isinstance(spec, dict):
        return _grid_from_data(spec, "grid", Path.cwd())
    path = Path(spec)
    return _grid_from_data(read_toml(path, "grid file"), str(path), path.parent)


def _grid_from_data(
    data: dict[str, Any], where: str, root: Path
) -> list[tuple[Case, dict[str, Any]]]:
    unknown = set(data) - {"base", "id", "set", "grid", "description"}
    if unknown:
        raise CaseError(f"{where}: unknown key(s) {sorted(unknown)} (known: base, id, set, grid)")
    if "base" not in data:
        raise CaseError(f"{where}: missing required key 'base'")
    from .cases import resolve

    base_ref = str(data["base"])
    base_path = root / base_ref
    base = load_case(base_path) if base_path.suffix == ".toml" else resolve(base_ref)
    grid = data.get("grid", {})
    if not isinstance(grid, dict) or not grid:
        raise CaseError(f"{where}: [grid] must list at least one key = [values]")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise CaseError(f"{where}: [grid] {key} must be a non-empty list")
    prefix = str(data.get("id", base.case_id))
    fixed = data.get("set", {})
    base = apply_keys(base, fixed, f"{where}: [set]")
    keys = list(grid)
    out = []
    for n, values in enumerate(product(*(grid[k] for k in keys))):
        point = dict(zip(keys, values, strict=True))
        case = apply_keys(base, point, f"{where}: [grid]").replace(case_id=f"{prefix}-g{n:03d}")
        out.append((case, point))
    return out


def apply_keys(case: Case, changes: dict[str, Any], where: str = "changes") -> Case:
    """``case`` with "section.key" changes, keys in any unit a case file accepts."""
    import dataclasses

    replaced: dict[str, Any] = {}
    for key, value in changes.items():
        if "." not in key:
            raise CaseError(f"{where}: key {key!r} must be 'section.key'")
        section, name = key.split(".", 1)
        if section not in _SECTIONS:
            raise CaseError(f"{where}: unknown section {section!r} in {key!r}")
        fields = {f.name: f for f in dataclasses.fields(_SECTIONS[section])}
        target, factor = _match_field(name, fields)
        if target is None:
            raise CaseError(f"{where}: unknown key {key!r}")
        if factor != 1.0:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CaseError(f"{where}: {key} = {value!r}: must be a number")
            value = value * factor
        replaced[f"{section}.{target}"] = value
    return case.replace(**replaced)


def collect_cases(specs: Sequence[str]) -> list[tuple[Case, dict[str, Any]]]:
    """Cases from CLI words: shipped ids, case files, grid specs (a TOML with [grid]);
    no words means the paper's S1–S50."""
    from .cases import paper, paper_ids, resolve

    if not specs:
        return [(paper(i), {}) for i in paper_ids()]
    out: list[tuple[Case, dict[str, Any]]] = []
    for spec in specs:
        path = Path(spec)
        if path.suffix == ".toml" and path.exists():
            data = read_toml(path)
            if "grid" in data:
                out.extend(_grid_from_data(data, str(path), path.parent))
            else:
                out.append((case_from_file_data(data, path), {}))
        else:
            out.append((resolve(spec), {}))
    ids = [c.case_id for c, _ in out]
    dupes = sorted({i for i in ids if ids.count(i) > 1})
    if dupes:
        raise CaseError(f"sweep: case ids must be unique; repeated: {', '.join(dupes)}")
    return out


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
    from .api import run

    t0 = time.perf_counter()
    row: dict[str, Any] = {"case_id": case.case_id, "input_hash": case.input_hash()}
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
    """Finished rows in a sweep folder, by case id (the newest one per id)."""
    rows: dict[str, tuple[float, dict[str, Any]]] = {}
    folder = out / "rows"
    if not folder.is_dir():
        return {}
    for path in folder.glob("*.json"):
        try:
            row = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):  # pragma: no cover - never half-written
            continue
        mtime = path.stat().st_mtime
        cid = row.get("case_id")
        if cid is not None and (cid not in rows or rows[cid][0] < mtime):
            rows[cid] = (mtime, row)
    return {cid: r for cid, (_, r) in rows.items()}


def write_table(
    out: Path, order: Iterable[str] | None = None, rows: dict[str, dict[str, Any]] | None = None
):
    """Fold the rows (default: those in ``out``/rows) into results.csv (atomically);
    return the table."""
    import pandas as pd

    rows = load_rows(out) if rows is None else rows
    ids = list(order) if order is not None else sorted(rows)
    table = pd.DataFrame([rows[i] for i in ids if i in rows])
    if len(table):
        table = table.set_index("case_id")
    tmp_text = table.to_csv()
    write_text(out / "results.csv", tmp_text)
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
    out = Path(out)
    (out / "rows").mkdir(parents=True, exist_ok=True)
    pairs = [(c, {}) if isinstance(c, Case) else c for c in cases]
    order = [c.case_id for c, _ in pairs]
    t0 = time.perf_counter()
    done = load_rows(out)
    todo = []
    skipped = 0
    from .api import RUN_OVERRIDES, with_overrides

    overrides = {k: run_options.get(k) for k in RUN_OVERRIDES}
    for case, params in pairs:
        effective = with_overrides(case, **overrides)
        row = done.get(case.case_id)
        if row is not None and row.get("input_hash") == effective.input_hash():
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
    if result.table is None:  # nothing ran: the table of what was already there
        result.table = write_table(out, order, done)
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


__all__ = ["SweepResult", "collect_cases", "grid_cases", "sweep"]
