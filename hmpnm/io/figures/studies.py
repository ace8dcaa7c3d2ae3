"""Figures of the studies: the speed–accuracy chart and the reproduction report's plots."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .style import pyplot

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

#: Errors below this are drawn at it (a log axis has no zero).
ERROR_FLOOR = 1e-7


def speed_accuracy_chart(table) -> Figure:
    """Log wall time against log error, a marker per method, a panel per case and
    lattice size with its reference (interval, converged or not, its DEM relaxation
    tolerance) in the title and its Pareto front: per size a row of the worst error
    and a row of max |u| error alone."""
    import numpy as np

    plt = pyplot()
    t = table[table["failed"] == ""]
    sizes = list(dict.fromkeys(t["n"]))
    ncol = t.groupby("n")["case"].nunique().max()
    # per size, a row of the worst error and a row of max |u| alone (the model error)
    ys = [("error", "error vs reference")]
    if "err_max_u" in t:
        ys.append(("err_max_u", "max |u| error vs reference"))
    panels = []
    for size in sizes:
        cases = list(t[t["n"] == size].groupby("case", sort=False))
        for y in ys:
            row = [(c, g, y) for c, g in cases]
            panels += row + [None] * (ncol - len(row))
    nrow = len(sizes) * len(ys)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.0 * ncol, 3.7 * nrow + 1.8), squeeze=False)
    methods = list(dict.fromkeys(t["method"]))
    # auto has its own conspicuous marker; the others a marker and colour each
    markers = "osD^vPXph<>8Hd"
    cmap = plt.get_cmap("tab20")
    others = [m for m in methods if m != "auto"]
    style = {m: (markers[i % len(markers)], cmap(i % 20)) for i, m in enumerate(others)}
    style["auto"] = ("*", "k")
    for ax, panel in zip(axes.ravel(), panels, strict=False):
        if panel is None:
            ax.axis("off")
            continue
        case, grp, (ycol, ylabel) = panel
        err = np.maximum(grp[ycol].to_numpy(dtype=float), ERROR_FLOOR)
        wall = grp["wall_s"].to_numpy(dtype=float)
        valid = grp["valid"].to_numpy(dtype=bool) if "valid" in grp else np.ones(len(grp), bool)
        is_ref = grp["is_reference"].to_numpy(dtype=bool) if "is_reference" in grp else None
        for i, (m, w, e, ok) in enumerate(zip(grp["method"], wall, err, valid, strict=True)):
            mk, col = style[m]
            if ok:
                size = 110 if m == "auto" else 40
                ax.scatter(
                    w, e, marker=mk, color=col, s=size, edgecolors="k", linewidths=0.4, zorder=3
                )
            else:  # outside the model's validity: drawn apart, never on the front
                ax.scatter(w, e, marker="x", color="grey", s=40, zorder=3)
            if is_ref is not None and is_ref[i]:
                ax.scatter(w, e, marker="o", s=160, facecolors="none", edgecolors="r", zorder=4)
        if ycol == "error":
            front = grp["pareto"].to_numpy(dtype=bool)
            order = np.argsort(wall[front])
            ax.plot(wall[front][order], err[front][order], "k--", lw=0.8, zorder=2)
            ax.axhline(0.05, color="grey", lw=0.5, ls=":")
        else:  # fidelity auto's bound on a rung's measured max |u| error
            ax.axhline(0.10, color="r", lw=0.6, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        r = grp.iloc[0]
        title = f"{case} ({r['regime']}), n = {r['n']}"
        if "reference" in grp:
            state = (
                f"converged: moved {100 * r['reference_change']:.2g} % at the last halving"
                if r["reference_converged"]
                else f"NOT converged: last halving moved {100 * r['reference_change']:.2g} %"
                if r["reference_change"] == r["reference_change"]  # not nan
                else "NOT converged: the last pair is outside the model's validity"
            )
            note = r.get("reference_note")
            if isinstance(note, str) and note:
                state += "; every event failed"
            tol = r.get("reference_dem_tol")
            at = f", unbalanced_tol {tol:g}" if isinstance(tol, float) and tol == tol else ""
            why = r.get("reference_dem_tol_note")
            if isinstance(why, str) and why:  # the requested tolerance did not settle
                at += f" ({r.get('reference_dem_tol_requested', float('nan')):g} did not settle)"
            title += f"\nreference {r['reference']}{at}\n({state})"
        alone = f"{case}, n = {r['n']}: max |u| alone"
        ax.set_title(title if ycol == "error" else alone, fontsize=7)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="major", lw=0.3, alpha=0.5)
    for ax in axes.ravel()[len(panels) :]:
        ax.axis("off")
    handles = [
        plt.Line2D(
            [], [], marker=style[m][0], color=style[m][1], ls="", markeredgecolor="k", label=m
        )
        for m in methods
    ]
    handles.append(plt.Line2D([], [], color="k", ls="--", label="Pareto front"))
    handles.append(plt.Line2D([], [], color="r", ls=":", label="10 %: auto's bound (max |u|)"))
    handles.append(
        plt.Line2D([], [], marker="o", color="r", mfc="none", ls="", label="the reference")
    )
    if "valid" in t and not t["valid"].all():
        handles.append(
            plt.Line2D([], [], marker="x", color="grey", ls="", label="outside model validity")
        )
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=7, frameon=False)
    fig.suptitle(
        "Speed against accuracy vs a DEM reference converged in its coupling interval "
        "(error: worst of max |u|, RMSD, saturation, P_max, invaded set; floor 1e-7)",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.12, 1, 0.96))
    return fig


def saturation_vs_ca(table: pd.DataFrame) -> Figure:
    """Breakthrough saturation against Ca, a line per viscosity ratio M, deformed
    cases ringed (Fig. 5 style).  Columns: Ca, M, saturation_at_breakthrough, deformed."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.4))
    for m, grp in table.groupby("M"):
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
    return fig


def displacement_vs_pressure(
    table: pd.DataFrame, fit: tuple[float, float, float], deformation_fraction: float
) -> Figure:
    """max |u| / d against P_max/E with the power-law ``fit`` (c, k, R²) drawn
    (Fig. 7a style).  Columns: P_max_over_E, max_displacement_over_diameter,
    deformed, in_fit (the cases the fit used)."""
    import numpy as np

    plt = pyplot()
    c, k, r2 = fit
    pu = table
    valid = pu["in_fit"].astype(bool)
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
    if np.isfinite(k):  # else too few moved grains to fit (said in the report)
        xs = np.logspace(*np.log10(pu["P_max_over_E"].agg(["min", "max"]).to_numpy()), 50)
        label = f"fit: |u|/d = {c:.3g}·(P_max/E)^{k:.2f}, R² = {r2:.2f}"
        ax.plot(xs, c * xs**k, "k--", lw=1, label=label)
    ax.axhline(deformation_fraction, color="tab:red", lw=0.6, ls=":")
    for cid, r in pu.iterrows():
        ax.annotate(
            cid,
            (r.P_max_over_E, r.max_displacement_over_diameter),
            fontsize=5,
            xytext=(2, 2),
            textcoords="offset points",
        )
    ax.set_xscale("log")
    if (pu["max_displacement_over_diameter"] > 0).any():  # else no grain moved
        ax.set_yscale("log")
    ax.set_xlabel(r"$P_\mathrm{max}/E$ (E = 2E*)")
    ax.set_ylabel("max |u| / grain diameter")
    ax.legend(frameon=False, fontsize=7, loc="upper left")
    ax.grid(True, which="major", lw=0.3, alpha=0.5)
    ax.set_title("Largest displacement against injection pressure / stiffness")
    return fig


def histories(runs: dict[str, pd.DataFrame], threshold_m: float) -> Figure:
    """Inlet pressure and max |u| against injected volume, a line per case (Figs. 2–4
    style); ``runs`` maps case id to its history.csv, ``threshold_m`` is drawn."""
    plt = pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10.0, 4.0))
    for cid, h in runs.items():
        a1.plot(h["injected_volume_m3"] * 1e6, h["inlet_pressure_Pa"] / 1e3, lw=1, label=cid)
        a2.plot(h["injected_volume_m3"] * 1e6, h["max_displacement_m"] * 1e3, lw=1, label=cid)
    a1.set_xlabel("injected volume (ml)")
    a1.set_ylabel("inlet pressure (kPa)")
    a1.set_yscale("log")
    a2.set_xlabel("injected volume (ml)")
    a2.set_ylabel("max |u| (mm)")
    if any((h["max_displacement_m"] > 0).any() for h in runs.values()):  # else nothing moved
        a2.set_yscale("log")
    a2.axhline(threshold_m * 1e3, color="k", ls="--", lw=0.7)
    for a in (a1, a2):
        a.grid(True, lw=0.3, alpha=0.5)
        a.legend(frameon=False, fontsize=8)
    fig.suptitle("Inlet pressure and largest displacement during injection")
    return fig


def lenormand_diagram(table: pd.DataFrame) -> Figure:
    """Breakthrough saturation over log Ca × log M (Lenormand's phase diagram).
    Columns: Ca, M, saturation."""
    import numpy as np

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.4))
    sc = ax.scatter(
        np.log10(table["Ca"]),
        np.log10(table["M"]),
        c=table["saturation"],
        s=260,
        marker="s",
        cmap="viridis",
        vmin=0,
        vmax=1,
        edgecolors="k",
        linewidths=0.4,
    )
    for x, y, v in zip(
        np.log10(table["Ca"]), np.log10(table["M"]), table["saturation"], strict=True
    ):
        ax.annotate(f"{v:.2f}", (x, y), ha="center", va="center", fontsize=6, color="w")
    fig.colorbar(sc, ax=ax).set_label("saturation at breakthrough")
    ax.set_xlabel("log10 Ca")
    ax.set_ylabel("log10 M")
    lo_x, hi_x = np.log10(table["Ca"]).min() - 0.7, np.log10(table["Ca"]).max() + 0.7
    lo_y, hi_y = np.log10(table["M"]).min() - 0.9, np.log10(table["M"]).max() + 0.9
    ax.set_xlim(lo_x, hi_x)
    ax.set_ylim(lo_y, hi_y)
    ax.text(hi_x - 0.2, hi_y - 0.4, "stable displacement", fontsize=7, ha="right")
    ax.text(hi_x - 0.2, lo_y + 0.2, "viscous fingering", fontsize=7, ha="right")
    ax.text(lo_x + 0.2, lo_y + 0.2, "capillary fingering", fontsize=7)
    ax.set_title("Drainage regimes (Lenormand et al. 1988): hmpnm's saturations")
    return fig


def fractal_dimension_plot(fits: list[dict]) -> Figure:
    """IP cluster mass at breakthrough against the domain size L (log–log), the mean
    ln M per size with its standard error and each fitted line M ∝ L^D.  Each dict:
    estimator, trapping, L, mean, se (of ln M), D, stderr, reference."""
    import numpy as np

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.2))
    colours = {True: "tab:blue", False: "tab:orange"}
    for f in fits:
        x = np.log(np.asarray(f["L"], dtype=float))
        y = np.asarray(f["mean"], dtype=float)
        marker = "o" if f["estimator"] == "M(L)" else "s"
        label = (
            f"{f['estimator']}, {'with' if f['trapping'] else 'without'} trapping: "
            f"D = {f['D']:.3f} ± {f['stderr']:.3f} (ref. {f['reference']:.3f})"
        )
        c = colours[f["trapping"]]
        ax.errorbar(x, y, yerr=f["se"], fmt=marker, color=c, ms=4, label=label)
        w = 1.0 / np.maximum(np.asarray(f["se"], dtype=float), 1e-12) ** 2
        xm, ym = np.average(x, weights=w), np.average(y, weights=w)  # the fit's centre
        ax.plot(x, ym + f["D"] * (x - xm), "-", color=c, lw=0.7)
    ax.set_xlabel("ln L (L: domain side in pore spacings)")
    ax.set_ylabel("mean ln M (pores)")
    ax.legend(frameon=False, fontsize=6)
    ax.set_title("Invasion-percolation cluster at breakthrough (full domain)")
    return fig
