"""The paper's study, end to end: sweep S1–S50 and write a report with figures.

``reproduce(out)`` runs the sweep (resumable, in ``out/sweep``), then writes
``out/report.md`` with PNG figures in ``out/figures`` and, beside each figure,
the CSV of the numbers it shows.  Every number in the report comes from the
run; the paper's own values come from its tables (data/).
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import dimensionless as dl
from .api import DEFORMATION_FRACTION
from .cases import experiments, paper, paper_ids, paper_table
from .io import write_text

#: Cases shown in the history and field figures (the paper's Fig. 2 groups draw from these).
CONTRASTING = ("S1", "S3", "S10", "S16", "S17", "S48")


@dataclass
class Statement:
    """One qualitative statement of the paper, checked against our sweep."""

    key: str
    paper: str
    where: str
    check: Callable[[pd.DataFrame], tuple[bool, str]]
    explanation: str | Callable[[pd.DataFrame], str] = ""

    def explain(self, t: pd.DataFrame) -> str:
        """Why our result differs, worded from the numbers of ``t``."""
        text = self.explanation(t) if callable(self.explanation) else self.explanation
        return text or (
            "Our run does not bear this out (values above). Each case is one network "
            "(seed 0); on a small lattice that randomness weighs more, and the spring "
            "model's pressure-only, shear-free mechanics differ from the paper's HM-PNM."
        )


def _u(t: pd.DataFrame, cid: str) -> float:
    return float(t.loc[cid, "max_displacement_m"])


def _sat(t: pd.DataFrame, cid: str) -> float:
    return float(t.loc[cid, "saturation_at_breakthrough"])


def _series(t: pd.DataFrame, ids: tuple[str, ...], col: str, fmt: str = "{:.3g}") -> str:
    return ", ".join(f"{i} {fmt.format(float(t.loc[i, col]))}" for i in ids)


def _monotone(t: pd.DataFrame, ids: tuple[str, ...], col: str, rising: bool) -> bool:
    v = [float(t.loc[i, col]) for i in ids]
    return all((b > a) if rising else (b < a) for a, b in itertools.pairwise(v))


def _trend(ids: tuple[str, ...], col: str, rising: bool, unit: str = "mm", scale: float = 1e3):
    def check(t: pd.DataFrame) -> tuple[bool, str]:
        txt = ", ".join(f"{i} {scale * float(t.loc[i, col]):.3g}" for i in ids)
        return _monotone(t, ids, col, rising), f"{txt} {unit}"

    return check


def _deformed(yes: tuple[str, ...], no: tuple[str, ...]):
    def check(t: pd.DataFrame) -> tuple[bool, str]:
        ok = all(bool(t.loc[i, "deformed"]) for i in yes) and not any(
            bool(t.loc[i, "deformed"]) for i in no
        )
        parts = [
            f"{i} {'deformed' if t.loc[i, 'deformed'] else 'not deformed'} "
            f"({1e3 * _u(t, i):.3g} mm)"
            for i in (*yes, *no)
        ]
        return ok, "; ".join(parts)

    return check


def _saturation_values(pairs: tuple[tuple[str, float], ...], tol: float):
    def check(t: pd.DataFrame) -> tuple[bool, str]:
        ok = all(abs(_sat(t, i) - v) <= tol for i, v in pairs)
        txt = "; ".join(f"{i} {100 * _sat(t, i):.1f} % (paper {100 * v:.1f} %)" for i, v in pairs)
        return ok, txt

    return check


def _regime_check(t: pd.DataFrame) -> tuple[bool, str]:
    inside = t["regime"] != "none"
    deformed = t["deformed"].astype(bool)
    hits = int((inside & deformed).sum())
    miss = int((inside & ~deformed).sum())
    extra = int((~inside & deformed).sum())
    ok = miss == 0
    return ok, (
        f"{hits} of {int(inside.sum())} cases beyond a regime bound deformed; "
        f"{extra} more deformed in the transition zone ({', '.join(t.index[~inside & deformed])})"
    )


def _pattern_check(t: pd.DataFrame) -> tuple[bool, str]:
    low = t.loc[t["M"] < 1, "saturation_at_breakthrough"].median()
    high = t.loc[t["M"] > 1, "saturation_at_breakthrough"].median()
    return bool(
        low < high
    ), f"median saturation {100 * low:.0f} % (M < 1) vs {100 * high:.0f} % (M > 1)"


def _explain_q_saturation(t: pd.DataFrame) -> str:
    s7, s22, s3, s8 = (_sat(t, i) for i in ("S7", "S22", "S3", "S8"))
    parts = []
    if not (s7 > s22 > s3):
        parts.append(
            f"Ours rises from S7 ({100 * s7:.0f} %) through S22 ({100 * s22:.0f} %) to S3 "
            f"({100 * s3:.0f} %): a faster stable front sweeps more, as on the classical Ca–M "
            "diagram; the paper attributes its opposite trend to grains pushed towards the "
            "boundaries widening the central throats, a widening our spring pack keeps small "
            "at these rates."
        )
    if bool(t.loc["S8", "overlap_beyond_radius"]):
        parts.append(
            f"At S8 the inlet pressure reaches {t.loc['S8', 'P_max_Pa']:.3g} Pa, the Hertz "
            "overlaps pass a grain radius (outside the contact law's validity) and the pack "
            f"opens a channel the fluid follows: {100 * s8:.0f} % against the paper's ~30 %."
        )
    return " ".join(parts)


def _explain_sigma_saturation(t: pd.DataFrame) -> str:
    s16, s11 = _sat(t, "S16"), _sat(t, "S11")
    if s16 < s11:
        return (
            f"The direction agrees (S16 {100 * s16:.1f} % below S11 {100 * s11:.1f} %); the drop "
            f"is {100 * (s11 - s16):.1f} points against the paper's 21.3: the throats our "
            "spring pack widens at σ' = 0.25 kPa divert less of the front into channels."
        )
    return (
        f"Ours does not fall: S16 {100 * s16:.1f} % against S11 {100 * s11:.1f} %; the spring "
        "pack's widened throats do not channel the front here."
    )


def _explain_s46(t: pd.DataFrame) -> str:
    return (
        "S46 injects at Q = 1e-11 m³/s: its invasion is capillary and quasi-static, and its "
        f"largest inlet pressure is {t.loc['S46', 'P_max_Pa']:.3g} Pa against σ' = 25 kPa. "
        "In hmpnm the fluid acts on the grains only through pore pressures, which then move "
        f"no grain more than {1e3 * _u(t, 'S46'):.3g} mm; the paper's deformation there needs "
        "forces our pressure-only coupling does not have (interfacial forces on the grains, "
        "for instance)."
    )


def statements() -> list[Statement]:
    """The paper's qualitative statements, each with the check of our result."""
    return [
        Statement(
            "mu_saturation",
            "Higher invading viscosity raises the saturation at "
            "percolation (fingering at M < 1, stable at M > 1)",
            "§2.3.1, Fig. 2a",
            lambda t: (
                _monotone(t, ("S1", "S2", "S3"), "saturation_at_breakthrough", True),
                _series(t, ("S1", "S2", "S3"), "saturation_at_breakthrough"),
            ),
        ),
        Statement(
            "mu_deform",
            "Case S3 (μ_in = 28 mPa·s) deforms; deformation grows with μ_in",
            "§2.3.1",
            lambda t: (
                bool(t.loc["S3", "deformed"])
                and _monotone(t, ("S1", "S2", "S3"), "max_displacement_m", True),
                _trend(("S1", "S2", "S3"), "max_displacement_m", True)(t)[1],
            ),
        ),
        Statement(
            "q_deform_m_gt_1",
            "Deformation grows with the flow rate at M > 1",
            "§2.3.2, Fig. 2b",
            _trend(("S7", "S22", "S3", "S8"), "max_displacement_m", True),
        ),
        Statement(
            "q_deform_m_lt_1",
            "Deformation grows with the flow rate at M < 1",
            "§2.3.2",
            _trend(("S4", "S5", "S6"), "max_displacement_m", True),
        ),
        Statement(
            "q_saturation",
            "At M > 1 the saturation at percolation falls with the flow "
            "rate, from ~70 % (Q = 1e-8 m³/s) to ~30 % (Q = 1e-4 m³/s)",
            "§2.3.2",
            lambda t: (
                _monotone(t, ("S7", "S22", "S3", "S8"), "saturation_at_breakthrough", False)
                and abs(_sat(t, "S7") - 0.7) < 0.1
                and abs(_sat(t, "S8") - 0.3) < 0.1,
                _series(t, ("S7", "S22", "S3", "S8"), "saturation_at_breakthrough"),
            ),
            _explain_q_saturation,
        ),
        Statement(
            "gamma_deform",
            "Deformation grows with the interfacial tension",
            "§2.3.3, Fig. 2c",
            lambda t: (
                _monotone(t, ("S3", "S11", "S12"), "max_displacement_m", True)
                and _monotone(t, ("S1", "S9", "S10"), "max_displacement_m", True),
                _trend(("S3", "S11", "S12"), "max_displacement_m", True)(t)[1]
                + "; "
                + _trend(("S1", "S9", "S10"), "max_displacement_m", True)(t)[1],
            ),
        ),
        Statement(
            "estar_deform",
            "Stiffer grains deform less: E* = 500 kPa deforms, "
            "50 MPa shows no or minimal deformation",
            "§2.3.4, Fig. 2d",
            lambda t: (
                _monotone(t, ("S11", "S20", "S21"), "max_displacement_m", False)
                and bool(t.loc["S11", "deformed"])
                and not bool(t.loc["S21", "deformed"]),
                _trend(("S11", "S20", "S21"), "max_displacement_m", False)(t)[1],
            ),
        ),
        Statement(
            "sigma_deform",
            "A higher effective confining stress reduces deformation",
            "§2.3.5, Fig. 2e",
            _trend(("S16", "S17", "S11", "S36"), "max_displacement_m", False),
        ),
        Statement(
            "sigma_saturation",
            "Low confinement lowers the saturation at percolation: "
            "45.2 % at S16 (σ' = 0.25 kPa) against 66.5 % at S11 (σ' = 25 kPa)",
            "§2.3.5",
            lambda t: (
                _sat(t, "S16") < _sat(t, "S11")
                and _saturation_values((("S16", 0.452), ("S11", 0.665)), 0.05)(t)[0],
                _saturation_values((("S16", 0.452), ("S11", 0.665)), 0.05)(t)[1],
            ),
            _explain_sigma_saturation,
        ),
        Statement(
            "s17_s48",
            "S17 deforms, S48 does not, although S48 has the larger force ratios",
            "§3.2, Fig. 4",
            _deformed(("S17",), ("S48",)),
        ),
        Statement(
            "s46_s35",
            "S46 deforms, S35 does not",
            "§3.2, Fig. 4",
            _deformed(("S46",), ("S35",)),
            _explain_s46,
        ),
        Statement(
            "regime_bounds",
            "Deformation occurs beyond Pc/Pfrac ≈ 0.1 (capillary) or "
            "Pv/Pfrac ≈ 0.01 (drag), with a transition from Pc/Pfrac ≈ 1e-3",
            "§3.4, Fig. 6",
            _regime_check,
        ),
        Statement(
            "flow_pattern",
            "M < 1 gives fingering (low saturation), M > 1 stable displacement",
            "§3.1, Fig. 3",
            _pattern_check,
        ),
    ]


def power_law_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Least-squares fit of log y = log c + k log x; returns (c, k, R²)."""
    lx, ly = np.log10(x), np.log10(y)
    k, b = np.polyfit(lx, ly, 1)
    pred = k * lx + b
    ss_res = float(np.sum((ly - pred) ** 2))
    ss_tot = float(np.sum((ly - ly.mean()) ** 2))
    return 10**b, float(k), 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan


def _mm_range(values: pd.Series) -> str:
    """A length column (m) as "x" or "x–y" in mm."""
    lo, hi = 1e3 * float(values.min()), 1e3 * float(values.max())
    return f"{lo:.3g}" if math.isclose(lo, hi) else f"{lo:.3g}–{hi:.3g}"


def _md_table(df: pd.DataFrame, floatfmt: str = "{:.3g}") -> str:
    cols = [df.index.name or "", *map(str, df.columns)]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for idx, row in df.iterrows():
        cells = [str(idx)]
        for v in row:
            if isinstance(v, float | np.floating):
                cells.append("" if v != v else floatfmt.format(v))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def reproduce(
    out: str | Path,
    *,
    workers: int | None = None,
    n: int | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    **run_options: Any,
) -> dict[str, Any]:
    """Run S1–S50 (spring backend, the paper's n = 50 unless ``n``) and write the report."""
    from .sweep import sweep

    out = Path(out)
    t0 = time.perf_counter()
    case_list = [paper(i) for i in paper_ids()]
    if n is not None:
        case_list = [c.replace(**{"network.n": n}) for c in case_list]
    run_options.setdefault("backend", "spring")
    res = sweep(case_list, out / "sweep", workers=workers, progress=progress, **run_options)
    sweep_s = time.perf_counter() - t0
    table = res.table
    if res.failed:
        failed = ", ".join(c for c, _ in res.failures)
        table = table[table["status"] == "ok"]
    else:
        failed = ""
    info = write_report(out, table, sweep_s=sweep_s, failed=failed, n=n or 50)
    info["sweep_s"] = sweep_s
    info["total_s"] = time.perf_counter() - t0
    return info


def write_report(
    out: Path, table: pd.DataFrame, *, sweep_s: float, failed: str = "", n: int = 50
) -> dict[str, Any]:
    """Figures, their CSVs and report.md from a sweep's results table."""
    from . import figures as figs

    plt = figs._pyplot()
    fdir = out / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    t = table.copy()
    t["deformed"] = t["deformed"].astype(bool)
    written: dict[str, Path] = {}

    # 1. Dimensionless numbers beside the paper's Tables 1–2.
    ours = dl.table([paper(i) for i in t.index])
    cmp = dl.compare_with_reference(ours, paper_table())
    cmp.to_csv(out / "dimensionless_vs_paper.csv")
    worst = float(cmp[[f"{k}_rel_err" for k in dl.PRINTED_RATIOS]].max().max())
    written["dimensionless"] = out / "dimensionless_vs_paper.csv"

    # 2. Regime map, Fig. 6 style: (a) deformed or not, (b) max |u|.
    exp = experiments()
    rm = t[["Pc_over_Pfrac", "Pv_over_Pfrac", "regime", "deformed", "max_displacement_m"]]
    rm.to_csv(fdir / "regime_map.csv")
    outcomes = {c: {"deformed": bool(r.deformed)} for c, r in rm.iterrows()}
    fig = figs.regime_map(
        rm, exp, outcomes=outcomes, title="Regime map with hmpnm's outcomes (spring backend)"
    )
    written["regime_map"] = figs.save(fig, fdir / "regime_map.png")
    fig = figs.regime_map_displacement(rm)
    written["regime_map_displacement"] = figs.save(fig, fdir / "regime_map_displacement.png")

    # 3. Breakthrough saturation against Ca by viscosity ratio (Fig. 5 style).
    sc = t[["Ca", "M", "saturation_at_breakthrough", "deformed"]].sort_values(["M", "Ca"])
    sc.to_csv(fdir / "saturation_vs_ca.csv")
    fig, ax = plt.subplots(figsize=(6.0, 4.4))
    for m, grp in sc.groupby("M"):
        ax.plot(
            grp["Ca"], grp["saturation_at_breakthrough"], "o-", ms=4, lw=0.8, label=f"M = {m:g}"
        )
        ax.scatter(
            grp.loc[grp.deformed, "Ca"],
            grp.loc[grp.deformed, "saturation_at_breakthrough"],
            s=60,
            facecolors="none",
            edgecolors="k",
            lw=0.8,
        )
    ax.scatter([], [], s=60, facecolors="none", edgecolors="k", label="deformed")
    ax.set_xscale("log")
    ax.set_xlabel("capillary number Ca")
    ax.set_ylabel("saturation at breakthrough")
    ax.set_ylim(0, 1)
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(frameon=False, fontsize=8)
    ax.set_title("Breakthrough saturation against Ca")
    written["saturation_vs_ca"] = figs.save(fig, fdir / "saturation_vs_ca.png")

    # 4. max |u| against P_max/E with a power-law fit (Fig. 7a style).
    cols = ["P_max_over_E", "max_displacement_m", "max_displacement_over_diameter"]
    pu = t[[*cols, "deformed", "overlap_beyond_radius"]].copy()
    valid = (pu["max_displacement_m"] > 0) & ~pu["overlap_beyond_radius"].astype(bool)
    c, k, r2 = power_law_fit(
        pu.loc[valid, "P_max_over_E"].to_numpy(),
        pu.loc[valid, "max_displacement_over_diameter"].to_numpy(),
    )
    pu["fit"] = c * pu["P_max_over_E"] ** k
    pu["in_fit"] = valid
    pu.to_csv(fdir / "displacement_vs_pmax_over_e.csv")
    fig, ax = plt.subplots(figsize=(6.0, 4.4))
    ax.scatter(
        pu.loc[valid & ~pu.deformed, "P_max_over_E"],
        pu.loc[valid & ~pu.deformed, "max_displacement_over_diameter"],
        s=22,
        facecolors="white",
        edgecolors="k",
        label="not deformed",
    )
    ax.scatter(
        pu.loc[valid & pu.deformed, "P_max_over_E"],
        pu.loc[valid & pu.deformed, "max_displacement_over_diameter"],
        s=22,
        color="tab:red",
        edgecolors="k",
        lw=0.5,
        label="deformed",
    )
    if (~valid).any():
        ax.scatter(
            pu.loc[~valid, "P_max_over_E"],
            pu.loc[~valid, "max_displacement_over_diameter"],
            marker="x",
            color="grey",
            label="overlap > a (left out of the fit)",
        )
    xs = np.logspace(np.log10(pu["P_max_over_E"].min()), np.log10(pu["P_max_over_E"].max()), 50)
    ax.plot(
        xs, c * xs**k, "k--", lw=1, label=f"fit: |u|/d = {c:.3g}·(P_max/E)^{k:.2f}, R² = {r2:.2f}"
    )
    ax.axhline(DEFORMATION_FRACTION, color="tab:red", lw=0.6, ls=":")
    for cid, r in pu.iterrows():
        ax.annotate(
            cid,
            (r.P_max_over_E, r.max_displacement_over_diameter),
            fontsize=5,
            xytext=(2, 2),
            textcoords="offset points",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"$P_\mathrm{max}/E$ (E = 2E*)")
    ax.set_ylabel("max |u| / grain diameter")
    ax.legend(frameon=False, fontsize=7, loc="upper left")
    ax.grid(True, which="major", lw=0.3, alpha=0.5)
    ax.set_title("Largest displacement against injection pressure / stiffness")
    written["displacement_vs_pmax"] = figs.save(fig, fdir / "displacement_vs_pmax_over_e.png")

    # 5. Histories and fields of contrasting cases (Fig. 2–4 style).
    shown = [cid for cid in CONTRASTING if cid in t.index]
    hist_frames = []
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.0, 4.0))
    for cid in shown:
        h = pd.read_csv(out / "sweep" / "runs" / cid / "history.csv")
        h.insert(0, "case", cid)
        hist_frames.append(
            h[
                [
                    "case",
                    "event",
                    "injected_volume_m3",
                    "inlet_pressure_Pa",
                    "max_displacement_m",
                    "saturation",
                ]
            ]
        )
        a1.plot(h["injected_volume_m3"] * 1e6, h["inlet_pressure_Pa"] / 1e3, lw=1, label=cid)
        a2.plot(h["injected_volume_m3"] * 1e6, h["max_displacement_m"] * 1e3, lw=1, label=cid)
    if hist_frames:
        pd.concat(hist_frames).to_csv(fdir / "histories.csv", index=False)
    a1.set_xlabel("injected volume (ml)")
    a1.set_ylabel("inlet pressure (kPa)")
    a1.set_yscale("log")
    a2.set_xlabel("injected volume (ml)")
    a2.set_ylabel("max |u| (mm)")
    a2.set_yscale("log")
    a2.axhline(0.2, color="k", ls="--", lw=0.7)
    for a in (a1, a2):
        a.grid(True, lw=0.3, alpha=0.5)
        a.legend(frameon=False, fontsize=8)
    fig.suptitle("Inlet pressure and largest displacement during injection")
    written["histories"] = figs.save(fig, fdir / "histories.png")
    written["fields"] = figs.save(
        figs.field_panels(out / "sweep" / "runs", shown, t), fdir / "fields.png"
    )

    # 6. The paper's statements against ours.
    rows = []
    for st in statements():
        try:
            ok, ours_txt = st.check(t)
        except KeyError as exc:  # a case failed
            ok, ours_txt = False, f"case {exc} did not run"
        rows.append(
            {
                "statement": st.paper,
                "where": st.where,
                "hmpnm": ours_txt,
                "agrees": "agree" if ok else "disagree",
                "explanation": "" if ok else st.explain(t),
            }
        )
    agree = pd.DataFrame(rows)
    agree.to_csv(out / "agreement.csv", index=False)
    written["agreement"] = out / "agreement.csv"

    # The report.
    n_def = int(t["deformed"].sum())
    md = [
        "# Reproduction of the paper's parametric study with hmpnm",
        "",
        f"S1–S50 at n = {n} on the spring backend, every-event coupling; sweep wall time "
        f"{sweep_s:.1f} s. {len(t)} cases ran"
        + (f"; failed: {failed}" if failed else "")
        + f". {n_def} deformed (max |u| ≥ {_mm_range(t['deformation_threshold_m'])} mm). "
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
        f"Power law fitted to the {int(valid.sum())} cases whose overlaps stay below a grain "
        f"radius: max |u|/d = {c:.3g} (P_max/E)^{k:.3f}, R² = {r2:.3f}.",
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
        _md_table(agree.set_index("where")[["statement", "hmpnm", "agrees"]]),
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
    md += [
        "",
        "## Results table",
        "",
        _md_table(
            t[
                [
                    "events",
                    "saturation_at_breakthrough",
                    "P_max_Pa",
                    "max_displacement_m",
                    "deformed",
                    "fractured",
                    "regime",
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
        "worst_ratio_error": worst,
    }
