"""The paper's study, end to end: sweep S1–S50 and write a report with figures.

``reproduce(out)`` runs the sweep (resumable, in ``out/sweep``), then writes
``out/report.md`` with PNG figures in ``out/figures`` and, beside each figure,
the CSV of the numbers it shows.  Every number in the report comes from the
run; the paper's own values come from its tables (data/).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..backends import get as get_backend
from ..backends import options_for
from ..case import apply_keys, experiments, on_seed, paper, paper_ids, paper_table
from ..io import figures as figs
from ..io.atomic import write_text
from ..io.outdir import claim, holding
from ..jobs.run import RUN_OVERRIDES, with_overrides
from ..jobs.sweep import sweep
from ..physics import DEFORMATION_FRACTION
from ..physics import dimensionless as dl
from .beside import section as beside_section
from .markdown import md_table, mm_range, phrase_every
from .statements import NotCheckable, statements

#: The coupling interval of the second backend beside the study (the DEM engines'
#: default; for contact it moves S17's max |u| 0.03 % from every event).
BESIDE_EVERY = 25

#: Cases shown in the history and field figures (the paper's Fig. 2 groups draw from these).
CONTRASTING = ("S1", "S3", "S10", "S16", "S17", "S48")


def power_law_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares fit of log y = log c + k log x; returns (c, k, R²), all NaN where
    fewer than two distinct x leave nothing to fit."""
    if len(np.unique(x)) < 2:
        return math.nan, math.nan, math.nan
    lx, ly = np.log10(x), np.log10(y)
    k, b = np.polyfit(lx, ly, 1)
    pred = k * lx + b
    ss_res = float(np.sum((ly - pred) ** 2))
    ss_tot = float(np.sum((ly - ly.mean()) ** 2))
    return 10**b, float(k), 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan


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
    n: int = 50,
    run_ids: dict[str, str] | None = None,
    seeds: Sequence[int] = (),
    beside: tuple[str, pd.DataFrame, int, float] | None = None,
) -> dict[str, Any]:
    """Figures, their CSVs and report.md from a sweep's results table (one row per
    paper case; ``run_ids`` names the run folder drawn for each, ``seeds`` the
    seeds a seed-ensemble table was aggregated over; ``beside`` a second backend's
    (name, results table of every case that ran, coupling interval, sweep seconds))."""
    run_ids = run_ids or {}
    fdir = out / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    t = table.copy()
    t["deformed"] = t["deformed"].astype(bool)
    if "valid" not in t:  # rows from before the validity fields
        t["valid"] = True
    t["valid"] = t["valid"].fillna(True).astype(bool)
    if "validity_reasons" not in t:
        t["validity_reasons"] = ""
    t["validity_reasons"] = t["validity_reasons"].fillna("").astype(str)
    # cases whose result is outside the model's validity: in no statement check and
    # not in the power-law fit, listed apart
    outside = t[~t["valid"]]
    tv = t[t["valid"]]
    backend, coupling = what_ran(t)
    written: dict[str, Path] = {}

    # 1. Dimensionless numbers beside the paper's Tables 1–2.
    ours = dl.table([paper(i) for i in t.index])
    cmp = dl.compare_with_reference(ours, paper_table())
    cmp.to_csv(out / "dimensionless_vs_paper.csv")
    worst = float(cmp[[f"{k}_rel_err" for k in dl.PRINTED_RATIOS]].max().max())
    written["dimensionless"] = out / "dimensionless_vs_paper.csv"

    # 2. Regime map, Fig. 6 style: (a) deformed or not, (b) max |u|.
    exp = experiments()
    rm = t[["Pc_over_Pfrac", "Pv_over_Pfrac", "regime", "deformed", "max_displacement_m", "valid"]]
    rm.to_csv(fdir / "regime_map.csv")
    outcomes = {c: {"deformed": bool(r.deformed), "valid": bool(r.valid)} for c, r in rm.iterrows()}
    fig = figs.regime_map(
        rm,
        exp,
        outcomes=outcomes,
        title=f"Regime map with hmpnm's outcomes ({backend.removeprefix('the ')})",
    )
    written["regime_map"] = figs.save(fig, fdir / "regime_map.png")
    fig = figs.regime_map_displacement(rm)
    written["regime_map_displacement"] = figs.save(fig, fdir / "regime_map_displacement.png")

    # 3. Breakthrough saturation against Ca by viscosity ratio (Fig. 5 style).
    sc = t[["Ca", "M", "saturation_at_breakthrough", "deformed"]].sort_values(["M", "Ca"])
    sc.to_csv(fdir / "saturation_vs_ca.csv")
    fig = figs.saturation_vs_ca(sc)
    written["saturation_vs_ca"] = figs.save(fig, fdir / "saturation_vs_ca.png")

    # 4. max |u| against P_max/E with a power-law fit (Fig. 7a style).
    cols = ["P_max_over_E", "max_displacement_m", "max_displacement_over_diameter"]
    pu = t[[*cols, "deformed", "overlap_beyond_radius", "valid"]].copy()
    valid = (pu["max_displacement_m"] > 0) & ~pu["overlap_beyond_radius"].astype(bool) & pu["valid"]
    c, k, r2 = power_law_fit(
        pu.loc[valid, "P_max_over_E"].to_numpy(),
        pu.loc[valid, "max_displacement_over_diameter"].to_numpy(),
    )
    pu["fit"] = c * pu["P_max_over_E"] ** k
    pu["in_fit"] = valid
    pu.to_csv(fdir / "displacement_vs_pmax_over_e.csv")
    fig = figs.displacement_vs_pressure(pu, (c, k, r2), DEFORMATION_FRACTION)
    written["displacement_vs_pmax"] = figs.save(fig, fdir / "displacement_vs_pmax_over_e.png")

    # 5. Histories and fields of contrasting cases (Fig. 2–4 style).
    shown = [cid for cid in CONTRASTING if cid in t.index]
    runs = out / "sweep" / "runs"
    hist = {cid: pd.read_csv(runs / run_ids.get(cid, cid) / "history.csv") for cid in shown}
    if hist:
        cols = ["event", "injected_volume_m3", "inlet_pressure_Pa", "max_displacement_m"]
        frames = [h[[*cols, "saturation"]].assign(case=cid) for cid, h in hist.items()]
        pd.concat(frames)[["case", *cols, "saturation"]].to_csv(fdir / "histories.csv", index=False)
    fig = figs.histories(hist, float(t["deformation_threshold_m"].median()))
    written["histories"] = figs.save(fig, fdir / "histories.png")
    written["fields"] = figs.save(
        figs.field_panels(runs, shown, t, folders=run_ids), fdir / "fields.png"
    )

    # 6. The paper's statements against ours.
    # Checked on the valid cases only; a statement that needs a case outside the
    # model's validity, or one that failed, is "not checked" (never "agree").
    rows = []
    for st in statements():
        explanation = ""
        try:
            ok, ours_txt = st.check(tv)
            verdict = "agree" if ok else "disagree"
            if not ok:
                explanation = st.explain(tv)
        except NotCheckable as exc:
            ours_txt, verdict = str(exc), "not checked"
        except KeyError as exc:
            cid = exc.args[0] if exc.args else None
            if cid in outside.index:
                why = outside.loc[cid, "validity_reasons"] or "no reason given"
                ours_txt = f"{cid} is outside the model's validity ({why})"
            elif isinstance(cid, str) and cid in paper_ids():
                ours_txt = f"{cid} failed or did not run"
            else:
                raise
            verdict = "not checked"
        rows.append(
            {
                "key": st.key,
                "statement": st.paper,
                "where": st.where,
                "hmpnm": ours_txt,
                "agrees": verdict,
                "explanation": explanation,
            }
        )
    agree = pd.DataFrame(rows)
    agree.to_csv(out / "agreement.csv", index=False)
    written["agreement"] = out / "agreement.csv"

    # The report.
    n_def = int(tv["deformed"].sum())  # a flagged case is no answer: counted apart
    md = [
        "# Reproduction of the paper's parametric study with hmpnm",
        "",
        f"S1–S50 at n = {n} on {backend}, {coupling}"
        + (
            f", each on seeds {', '.join(map(str, seeds))} (verdicts as k of {len(seeds)} "
            "seeds, max |u| as mean ± sd; the statements below are checked on the seed "
            "means and the majority verdicts; figures 5 show seed "
            f"{seeds[0]})"
            if seeds
            else ""
        )
        + "; sweep wall time "
        f"{sweep_s:.1f} s. {len(t)} cases ran"
        + (f"; failed: {failed}" if failed else "")
        + (f"; {len(outside)} outside the model's validity (listed below)" if len(outside) else "")
        + f". {n_def} of the {len(tv)} valid cases deformed "
        f"(max |u| ≥ {mm_range(t['deformation_threshold_m'])} mm). "
        "How to read this: docs/report.md.",
        "",
        "## 1. Dimensionless numbers (Tables 1–2)",
        "",
        f"All four printed ratios of every case within {100 * worst:.2f} % of the paper's "
        "(`dimensionless_vs_paper.csv`).",
        "",
        "## 2. Regime map (Fig. 6)",
        "",
        "![regime map](figures/regime_map.png)",
        "",
        "![regime map, max |u|](figures/regime_map_displacement.png)",
        "",
        "## 3. Breakthrough saturation against Ca (Fig. 5 style)",
        "",
        "![saturation](figures/saturation_vs_ca.png)",
        "",
        "## 4. Largest displacement against P_max/E (Fig. 7a)",
        "",
        (
            f"Power law fitted to the {int(valid.sum())} cases whose overlaps stay below a "
            f"grain radius and whose results are within the model's validity: "
            f"max |u|/d = {c:.3g} (P_max/E)^{k:.3f}, R² = {r2:.3f}."
            if math.isfinite(k)
            else f"No power law fitted: {int(valid.sum())} valid cases moved a grain at all "
            "(at least two at different P_max/E are needed)."
        ),
        "",
        "![displacement](figures/displacement_vs_pmax_over_e.png)",
        "",
        "## 5. Histories and fields of contrasting cases (Figs. 2–4)",
        "",
        "![histories](figures/histories.png)",
        "",
        "![fields](figures/fields.png)",
        "",
        "## 6. The paper's statements and ours",
        "",
        md_table(agree.set_index("where")[["statement", "hmpnm", "agrees"]]),
        "",
        "### Disagreements",
        "",
    ]
    dis = agree[agree["agrees"] == "disagree"]
    if len(dis) == 0:
        md.append("None.")
    for _, r in dis.iterrows():
        md += [
            f"- **{r['where']}: {r['statement']}** — hmpnm: {r['hmpnm']}. {r['explanation']}",
            "",
        ]
    unchecked = agree[agree["agrees"] == "not checked"]
    if len(unchecked):
        md += ["### Not checked", ""]
        for _, r in unchecked.iterrows():
            md += [f"- **{r['where']}: {r['statement']}** — {r['hmpnm']}.", ""]
    md += [
        "",
        "## 7. Outside the model's validity",
        "",
    ]
    if len(outside) == 0:
        md.append("None: every case that ran is within the model's validity.")
    else:
        md += [
            (
                "This case ran, but its result is"
                if len(outside) == 1
                else f"These {len(outside)} cases ran, but their results are"
            )
            + " outside the model's validity: left out of every statement check (§6) and "
            "of the power-law fit (§4), never counted as agreeing with the paper.",
            "",
        ]
        for cid, r in outside.iterrows():
            md.append(f"- {cid}: {r['validity_reasons'] or 'no reason given'}")
    if beside is not None:
        md += beside_section(out, t, backend, beside, written)
    md += [
        "",
        "## Results table",
        "",
        md_table(
            t[
                [
                    "events",
                    "saturation_at_breakthrough",
                    "P_max_Pa",
                    "max_displacement_m",
                    "deformed",
                    "fractured",
                    "regime",
                    "valid",
                    *(["deformed_seeds", "max_displacement_sd_m"] if seeds else []),
                ]
            ]
        ),
        "",
    ]
    write_text(out / "report.md", "\n".join(md))
    written["report"] = out / "report.md"
    return {
        "written": written,
        "exponent": k,
        "r2": r2,
        "agree": int((agree["agrees"] == "agree").sum()),
        "disagree": len(dis),
        "not_checked": len(unchecked),
        "invalid": len(outside),
        "worst_ratio_error": worst,
    }
