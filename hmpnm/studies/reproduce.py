"""The paper's study, end to end: sweep S1–S50 and write a report with figures.

``reproduce(out)`` runs the sweep (resumable, in ``out/sweep``), then writes
``out/report.md`` with PNG figures in ``out/figures`` and, beside each figure,
the CSV of the numbers it shows.  Every number in the report comes from the
run; the paper's own values come from its tables (data/).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from ..backends import get as get_backend
from ..backends import options_for
from ..case import apply_keys, on_seed, paper, paper_ids
from ..io.atomic import write_text
from ..io.outdir import claim, holding
from ..jobs.run import RUN_OVERRIDES, with_overrides
from ..jobs.sweep import sweep
from . import report_sections as rs
from .beside import section as beside_section
from .markdown import phrase_every
from .report_sections import CONTRASTING as CONTRASTING  # (re-exported)
from .report_sections import power_law_fit as power_law_fit  # (re-exported)

#: The coupling interval of the second backend beside the study (the DEM engines'
#: default; for contact it moves S17's max |u| 0.03 % from every event).
BESIDE_EVERY = 25


def reproduce(
    out: str | Path,
    *,
    workers: int | None = None,
    n: int | None = None,
    seeds: Sequence[int] | None = None,
    beside: str | None = "default",
    beside_every: int = BESIDE_EVERY,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    sets: dict[str, Any] | None = None,
    **run_options: Any,
) -> dict[str, Any]:
    """Run S1–S50 (spring backend, the paper's n = 50 unless ``n``) and write the report.

    With ``seeds`` every case runs once per network seed (ids ``S17-s0`` …) and the
    report gives each verdict as "k of N seeds" with the mean ± sd of max |u|; the
    paper's statements are checked on the seed means and majority verdicts.
    ``beside`` names a second backend whose verdicts the report puts beside the
    study's and the paper's (run on the same cases, coupled every ``beside_every``
    events, in ``out/sweep-NAME``): "default" is contact beside a spring study and
    none otherwise; None runs none.  ``sets`` changes every case (``{"network.pack":
    "random"}``), as a sweep's ``--set``."""
    out = Path(out)
    sets = dict(sets or {})
    apply_keys(paper("S1"), sets, "--set")  # a bad change is refused before the folder is claimed
    study_backend = run_options.get("backend") or "spring"
    if beside == "default":
        beside = "contact" if study_backend == "spring" else None
    if beside == study_backend:
        beside = None
    # a bad [run] override, or a backend beside that is not one, is refused before
    # the folder is claimed
    with_overrides(paper("S1"), **{k: run_options.get(k) for k in RUN_OVERRIDES})
    # and a misspelt backend option (the study backend's share of them)
    options_for(get_backend(study_backend), run_options.get("backend_options"))
    if beside:
        with_overrides(paper("S1"), backend=beside, coupling_every=beside_every)
    # new, empty, or an earlier report's, held from here on (and the sweep holds out/sweep)
    with holding(out, "reproduce", resume=True):
        claim(out, "reproduce")
        t0 = time.perf_counter()
        case_list = [apply_keys(paper(i), sets, "--set") for i in paper_ids()]
        if n is not None:
            case_list = [c.replace(**{"network.n": n}) for c in case_list]
        ids = [c.case_id for c in case_list]
        seeds = list(seeds) if seeds else []
        if seeds:
            case_list = [on_seed(c, k) for c in case_list for k in seeds]
        run_options.setdefault("backend", "spring")
        n_runs = len(case_list)
        n_all = n_runs * (2 if beside else 1)

        def report(offset: int) -> Callable[[int, int, dict[str, Any]], None] | None:
            if progress is None:
                return None
            return lambda done, _total, row: progress(offset + done, n_all, row)

        res = sweep(case_list, out / "sweep", workers=workers, progress=report(0), **run_options)
        sweep_s = time.perf_counter() - t0
        if seeds:
            table = aggregate_seeds(res.table, ids, seeds)
            run_ids = {cid: f"{cid}-s{seeds[0]}" for cid in ids}
        else:
            table = res.table.loc[[i for i in ids if i in res.table.index]]  # the paper's
            run_ids = None
        other = None
        if beside:
            t1 = time.perf_counter()
            # the study's backend options are the study backend's, not the beside one's
            opts = {**run_options, "backend": beside, "coupling_every": beside_every}
            opts.pop("backend_options", None)
            res2 = sweep(
                case_list,
                out / f"sweep-{beside}",
                workers=workers,
                progress=report(n_runs),
                **opts,
            )
            t2 = res2.table
            t2 = (
                aggregate_seeds(t2, ids, seeds)
                if seeds
                else t2.loc[[i for i in ids if i in t2.index]]
            )
            other = (beside, t2, beside_every, time.perf_counter() - t1)
        bad = table[table["status"] != "ok"]
        failures = [(str(cid), str(err)) for cid, err in bad["error"].items()]
        if other is not None:  # the backend beside: its failures count too, named
            bad2 = other[1][other[1]["status"] != "ok"]
            failures += [(f"{cid} ({beside})", str(err)) for cid, err in bad2["error"].items()]
        info = write_report(
            out,
            table[table["status"] == "ok"],
            sweep_s=sweep_s,
            failed=", ".join(c for c, _ in failures),
            errors={str(cid): str(err) for cid, err in bad["error"].items()},
            n=n or 50,
            run_ids=run_ids,
            seeds=seeds,
            beside=other,
        )
        info["failed"] = len(failures)  # now or in an earlier run over this folder
        info["failures"] = failures
        info["sweep_s"] = sweep_s
        info["total_s"] = time.perf_counter() - t0
    return info


def aggregate_seeds(table: pd.DataFrame, ids: Sequence[str], seeds: Sequence[int]) -> pd.DataFrame:
    """One row per paper case from its runs ``ID-sK``: numbers as the mean over the
    seeds within the model's validity (``max_displacement_sd_m`` the sample sd),
    ``deformed_seeds`` / ``fractured_seeds`` their counts and ``deformed`` /
    ``fractured`` their majority, ``valid_seeds`` how many they are (with none, all
    seeds); valid only if every seed is; a case with a failed seed is failed."""
    rows = {}
    for cid in ids:
        runs = table.loc[[f"{cid}-s{k}" for k in seeds if f"{cid}-s{k}" in table.index]]
        row: dict[str, Any] = runs.iloc[0].to_dict() if len(runs) else {"status": "failed"}
        if len(runs) < len(seeds) or (runs["status"] != "ok").any():
            row["status"] = "failed"
            errs = runs.loc[runs["status"] != "ok", "error"] if len(runs) else pd.Series()
            row["error"] = "; ".join(f"{i}: {e}" for i, e in errs.items()) or "a seed is missing"
            rows[cid] = row
            continue
        valid = runs["valid"].astype(bool)
        answers = runs[valid] if valid.any() else runs  # a flagged seed is no answer
        for col in runs.columns:
            if col in ("deformed", "fractured", "valid", "overlap_beyond_radius", "rearranged"):
                continue
            values = pd.to_numeric(answers[col], errors="coerce")
            if values.notna().all() and runs[col].dtype != bool:
                row[col] = float(values.mean())
        for flag in ("deformed", "fractured"):
            k = int(answers[flag].astype(bool).sum())
            row[f"{flag}_seeds"] = k
            row[flag] = 2 * k > len(answers)
        row["max_displacement_sd_m"] = float(answers["max_displacement_m"].std(ddof=1))
        row["valid_seeds"] = int(valid.sum())
        row["valid"] = bool(valid.all())
        row["validity_reasons"] = "; ".join(
            f"{i}: {r}" for i, r in runs.loc[~valid, "validity_reasons"].items()
        )
        for flag in ("overlap_beyond_radius", "unstable", "rearranged"):
            if flag in runs:  # of the answers, as the numbers (not seed 0's row)
                row[flag] = bool(answers[flag].map(lambda v: v is True or str(v) == "True").any())
        row["seeds"] = len(runs)
        rows[cid] = row
    out = pd.DataFrame.from_dict(rows, orient="index")
    out.index.name = table.index.name
    return out


def what_ran(t: pd.DataFrame) -> tuple[str, str]:
    """(backend, coupling) as the rows of ``t`` record them: "the spring backend",
    "mechanics solved every 2 filling events"; mixed values are listed with counts."""
    names = t["backend"].value_counts() if "backend" in t else pd.Series(dtype=int)
    if len(names) == 1:
        backend = f"the {names.index[0]} backend"
    elif len(names):
        backend = "the backends " + ", ".join(f"{b} ({k} cases)" for b, k in names.items())
    else:
        backend = "a backend the rows do not record"
    every = t["coupling_every"] if "coupling_every" in t else pd.Series(dtype=float)
    if len(every) and every.notna().all():
        counts = every.astype(int).value_counts().sort_index()
        if len(counts) == 1:
            coupling = f"mechanics solved {phrase_every(int(counts.index[0]))}"
        else:
            coupling = "mechanics solved " + ", ".join(
                f"{phrase_every(int(k))} ({n} cases)" for k, n in counts.items()
            )
        if "coupling_every_final" in t:
            final = pd.to_numeric(t["coupling_every_final"], errors="coerce")
            refined = int((final < every).sum())
            if refined:
                coupling += f" (the interval was halved where too coarse in {refined} runs)"
    else:
        coupling = "a coupling interval the rows do not record"
    return backend, coupling


def write_report(
    out: Path,
    table: pd.DataFrame,
    *,
    sweep_s: float,
    failed: str = "",
    errors: Mapping[str, str] | None = None,
    n: int = 50,
    run_ids: dict[str, str] | None = None,
    seeds: Sequence[int] = (),
    beside: tuple[str, pd.DataFrame, int, float] | None = None,
) -> dict[str, Any]:
    """Figures, their CSVs and report.md from a sweep's results table (one row per
    paper case; ``run_ids`` names the run folder drawn for each, ``seeds`` the
    seeds a seed-ensemble table was aggregated over; ``beside`` a second backend's
    (name, results table of every case that ran, coupling interval, sweep seconds));
    ``errors`` the error of each study case that failed, by case id)."""
    fdir = out / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    t = rs.with_validity(table)
    # cases whose result is outside the model's validity: in no statement check and
    # not in the power-law fit, listed apart
    outside = t[~t["valid"]]
    tv = t[t["valid"]]
    backend, coupling = what_ran(t)
    written: dict[str, Path] = {}
    numbers, worst = rs.dimensionless_section(out, t, written)
    regime = rs.regime_map_section(fdir, t, backend, written)
    saturation = rs.saturation_section(fdir, t, written)
    displacement, (k, r2) = rs.displacement_section(fdir, t, written)
    contrasting = rs.contrasting_section(out, fdir, t, run_ids or {}, written)
    agreement, agree = rs.statements_section(out, tv, outside, written, errors)
    md = rs.opening(
        t,
        tv,
        outside,
        n=n,
        backend=backend,
        coupling=coupling,
        seeds=seeds,
        sweep_s=sweep_s,
        failed=failed,
    )
    md += [*numbers, *regime, *saturation, *displacement, *contrasting, *agreement]
    md += rs.outside_section(outside)
    md += rs.failed_section(errors or {})
    if beside is not None:
        md += beside_section(out, t, backend, beside, written)
    md += rs.results_section(t, seeds)
    write_text(out / "report.md", "\n".join(md))
    written["report"] = out / "report.md"
    return {
        "written": written,
        "exponent": k,
        "r2": r2,
        "agree": int((agree == "agree").sum()),
        "disagree": int((agree == "disagree").sum()),
        "not_checked": int((agree == "not checked").sum()),
        "invalid": len(outside),
        "worst_ratio_error": worst,
    }
