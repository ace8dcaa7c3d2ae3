"""Regime maps: the paper's pressure-ratio plane with cases and experiments (Fig. 6)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from ...physics import dimensionless as dl
from .style import pyplot

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure


def _scatter_yes_no(ax, x, y, mask, what: str, yes: dict, no: dict, **common) -> None:
    """Two marker styles for the points where ``mask`` holds ("deformed") or not."""
    import numpy as np

    mask = np.asarray(mask, dtype=bool)
    ax.scatter(x[mask], y[mask], label=f"{what}: deformed", **yes, **common)
    ax.scatter(x[~mask], y[~mask], label=f"{what}: not deformed", **no, **common)


def regime_map(
    simulations: pd.DataFrame,
    experiments: pd.DataFrame | None = None,
    outcomes: Mapping[str, Mapping[str, Any]] | None = None,
    capillary_bound: float = dl.CAPILLARY_BOUND,
    capillary_transition: float = dl.CAPILLARY_TRANSITION,
    drag_bound: float = dl.DRAG_BOUND,
    title: str = "Deformation regimes on the pressure-ratio map",
) -> Figure:
    """Pc/Pfrac against Pv/Pfrac on log axes with the regime bands shaded.

    ``simulations`` needs columns Pc_over_Pfrac and Pv_over_Pfrac indexed by
    case id; ``experiments`` the same plus ``deformation_observed`` (yes/no).
    ``outcomes`` (case id → {"deformed": bool, "valid": bool}) colours the simulated
    cases by their outcome, a case outside the model's validity (``valid`` False) a
    grey cross, no answer; without it they are drawn hollow.
    """
    plt = pyplot()
    import numpy as np

    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    pts = [simulations[["Pc_over_Pfrac", "Pv_over_Pfrac"]].to_numpy(dtype=float)]
    if experiments is not None and len(experiments):
        pts.append(experiments[["Pc_over_Pfrac", "Pv_over_Pfrac"]].to_numpy(dtype=float))
    allp = np.vstack(pts)
    xlo = min(1e-5, 10 ** np.floor(np.log10(allp[:, 0].min())))
    xhi = max(1.0, 10 ** np.ceil(np.log10(allp[:, 0].max())))
    ylo = min(1e-11, 10 ** np.floor(np.log10(allp[:, 1].min())))
    yhi = max(1.0, 10 ** np.ceil(np.log10(allp[:, 1].max())))

    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(xlo, xhi)
    ax.set_ylim(ylo, yhi)
    # Bands: transition (light), capillary-induced, drag-driven, mixed (overlap).
    ax.axvspan(capillary_transition, capillary_bound, color="tab:orange", alpha=0.10, lw=0)
    ax.axvspan(capillary_bound, xhi, color="tab:orange", alpha=0.28, lw=0)
    ax.axhspan(drag_bound, yhi, color="tab:blue", alpha=0.22, lw=0)
    ax.axvline(capillary_bound, color="tab:orange", lw=1.0)
    ax.axvline(capillary_transition, color="tab:orange", lw=0.8, ls=":")
    ax.axhline(drag_bound, color="tab:blue", lw=1.0)
    text = {"fontsize": 8, "alpha": 0.8}
    ax.text(
        capillary_bound * 1.3, drag_bound / 30, "capillary-induced", rotation=90, va="top", **text
    )
    ax.text(
        capillary_transition * 1.3, drag_bound / 30, "transition", rotation=90, va="top", **text
    )
    ax.text(xlo * 2, drag_bound * 2, "drag-driven", **text)
    ax.text(capillary_bound * 1.3, drag_bound * 2, "mixed", **text)
    ax.text(xlo * 2, ylo * 10, "no deformation", **text)

    x = simulations["Pc_over_Pfrac"].to_numpy(dtype=float)
    y = simulations["Pv_over_Pfrac"].to_numpy(dtype=float)
    if outcomes:
        deformed = np.array(
            [bool(outcomes.get(c, {}).get("deformed", False)) for c in simulations.index]
        )
        ok = np.array([bool(outcomes.get(c, {}).get("valid", True)) for c in simulations.index])
        _scatter_yes_no(
            ax, x[ok], y[ok], deformed[ok], "simulation", s=28, marker="o", zorder=3,
            yes={"c": "tab:red", "edgecolors": "k", "linewidths": 0.5},
            no={"c": "white", "edgecolors": "k", "linewidths": 0.7},
        )  # fmt: skip
        if not ok.all():
            ax.scatter(
                x[~ok], y[~ok], s=30, marker="x", c="0.45", linewidths=1.0, zorder=3,
                label="simulation outside the model's validity",
            )  # fmt: skip
    else:
        ax.scatter(
            x,
            y,
            s=26,
            marker="o",
            facecolors="white",
            edgecolors="k",
            linewidths=0.7,
            label="simulation cases S1–S50",
            zorder=3,
        )
    for cid, xi, yi in zip(simulations.index, x, y, strict=True):
        ax.annotate(str(cid), (xi, yi), xytext=(3, 2), textcoords="offset points", fontsize=5.5)

    if experiments is not None and len(experiments):
        xe = experiments["Pc_over_Pfrac"].to_numpy(dtype=float)
        ye = experiments["Pv_over_Pfrac"].to_numpy(dtype=float)
        seen = experiments["deformation_observed"].astype(str).str.lower().eq("yes").to_numpy()
        _scatter_yes_no(
            ax, xe, ye, seen, "experiment", s=44, marker="s", zorder=4,
            yes={"c": "tab:purple", "edgecolors": "k", "linewidths": 0.5},
            no={"c": "white", "edgecolors": "tab:purple", "linewidths": 1.0},
        )  # fmt: skip
        for cid, xi, yi in zip(experiments.index, xe, ye, strict=True):
            ax.annotate(
                str(cid),
                (xi, yi),
                xytext=(4, -8),
                textcoords="offset points",
                fontsize=6.5,
                color="tab:purple",
            )

    ax.set_xlabel(r"capillary pressure ratio $P_c/P_\mathrm{frac}$")
    ax.set_ylabel(r"viscous drag pressure ratio $P_v/P_\mathrm{frac}$")
    ax.set_title(title)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, frameon=False)
    ax.grid(True, which="major", lw=0.3, alpha=0.5)
    return fig


def regime_map_displacement(sims: pd.DataFrame, title: str | None = None) -> Figure:
    """The pressure-ratio map with every case coloured by its max |u| (Fig. 6b style)."""
    import numpy as np
    from matplotlib.colors import LogNorm

    fig = regime_map(sims, None, outcomes=None, title=title or "max |u| on the regime map")
    ax = fig.axes[0]
    u = np.maximum(sims["max_displacement_m"].to_numpy(dtype=float) * 1e3, 1e-6)
    sc = ax.scatter(
        sims["Pc_over_Pfrac"],
        sims["Pv_over_Pfrac"],
        c=u,
        s=34,
        cmap="plasma",
        norm=LogNorm(vmin=max(u.min(), 1e-5), vmax=u.max()),
        edgecolors="k",
        linewidths=0.4,
        zorder=5,
    )
    cb = fig.colorbar(sc, ax=ax, shrink=0.8)
    cb.set_label("max |u| (mm)")
    return fig


def regime_bounds_figure(
    tables: Mapping[str, pd.DataFrame],
    capillary_bound: float = dl.CAPILLARY_BOUND,
    drag_bound: float = dl.DRAG_BOUND,
) -> Figure:
    """One pressure-ratio panel per labelled sweep ("random/contact", …): valid deformed
    cases filled, valid undeformed hollow, outside validity as crosses; the paper's
    bounds dashed and the theoretical value 1 dotted."""
    import numpy as np

    plt = pyplot()
    labels = list(tables)
    fig, axes = plt.subplots(
        1, len(labels), figsize=(3.3 * len(labels), 3.4), squeeze=False, sharey=True
    )
    for ax, label in zip(axes[0], labels, strict=True):
        t = tables[label]
        t = t[t["status"] == "ok"]
        x = np.asarray(t["Pv_over_Pfrac"], dtype=float)
        y = np.asarray(t["Pc_over_Pfrac"], dtype=float)
        valid = np.asarray(t["valid"], dtype=bool)
        deformed = np.asarray(t["deformed"], dtype=bool)
        ax.scatter(x[valid & deformed], y[valid & deformed], s=18, c="tab:red", label="deformed")
        ax.scatter(
            x[valid & ~deformed], y[valid & ~deformed], s=18, facecolors="none",
            edgecolors="tab:blue", label="not deformed",
        )  # fmt: skip
        ax.scatter(x[~valid], y[~valid], s=18, marker="x", c="0.4", label="outside validity")
        ax.axvline(drag_bound, color="k", lw=0.8, ls="--")
        ax.axhline(capillary_bound, color="k", lw=0.8, ls="--")
        ax.axvline(1.0, color="k", lw=0.8, ls=":")
        ax.axhline(1.0, color="k", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("Pv / Pfrac")
        ax.set_title(label, fontsize=9)
        ax.grid(True, which="both", lw=0.3, alpha=0.4)
    axes[0, 0].set_ylabel("Pc / Pfrac")
    axes[0, -1].legend(fontsize=7, frameon=False, loc="lower right")
    fig.suptitle("Deformation on the pressure-ratio map by pack and backend", fontsize=10)
    return fig
