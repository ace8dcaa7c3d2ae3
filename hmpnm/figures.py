"""Paper-ready figures (matplotlib, Agg: no display needed)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import dimensionless as dl
from .io import atomic_path

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.rcParams.update(
        {
            "font.size": 9,
            "axes.titlesize": 10,
            "axes.labelsize": 10,
            "legend.fontsize": 8,
            "figure.dpi": 150,
            "savefig.dpi": 200,
            "savefig.bbox": "tight",
        }
    )
    return plt


def save(fig: Figure, path: str | Path) -> Path:
    """Save a figure atomically as PNG and close it."""
    plt = _pyplot()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
    return Path(path)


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
    ``outcomes`` (case id → {"deformed": bool, "max_u_m": float}) colours the
    simulated cases by their outcome; without it they are drawn hollow.
    """
    plt = _pyplot()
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
        _scatter_yes_no(
            ax, x, y, deformed, "simulation", s=28, marker="o", zorder=3,
            yes={"c": "tab:red", "edgecolors": "k", "linewidths": 0.5},
            no={"c": "white", "edgecolors": "k", "linewidths": 0.7},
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


def _pore_grid(network, values):
    import numpy as np

    return np.asarray(values, dtype=float).reshape(network.n, network.n)


def _field_axes(plt, ax):
    """(figure, axes) for a field map: a new figure unless ``ax`` is given."""
    if ax is None:
        return plt.subplots(figsize=(5.6, 4.8))
    return ax.figure, ax


def _finish_field(fig, ax, mappable, title: str, label: str):
    """Equal-aspect mm axes, the title and a colour bar labelled ``label``."""
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_title(title)
    fig.colorbar(mappable, ax=ax, shrink=0.85).set_label(label)
    return fig


def invasion_map(result, ax=None, title=None):
    """Pores coloured by the time they were invaded; trapped pores hatched grey."""
    plt = _pyplot()
    import numpy as np

    net = result.network
    fields = result.fields
    hist = result.outcome.history
    times = np.r_[0.0, [r["time_s"] for r in hist]]
    ev = fields["pore_invasion_event"]
    t_inv = np.where(ev >= 0, times[np.clip(ev, 0, len(times) - 1)], np.nan)
    fig, ax = _field_axes(plt, ax)
    d = net.spacing * 1e3
    extent = (0, net.n * d, 0, net.n * d)
    trapped = _pore_grid(net, fields["pore_trapped"])
    ax.imshow(
        np.where(trapped > 0, 1.0, np.nan),
        origin="lower",
        extent=extent,
        cmap="Greys",
        vmin=0,
        vmax=2.5,
        interpolation="nearest",
    )
    im = ax.imshow(
        _pore_grid(net, t_inv),
        origin="lower",
        extent=extent,
        cmap="viridis",
        interpolation="nearest",
    )
    x = fields["grain_positions_m"] * 1e3
    ax.plot(x[:, 0], x[:, 1], ".", ms=1.0, color="k", alpha=0.6)
    s = result.summary
    title = title or f"{s['case_id']}: invasion at breakthrough, S = {s['final_saturation']:.2f}"
    return _finish_field(fig, ax, im, title, "invasion time (s)")


def displacement_map(result, ax=None, title=None):
    """Grain displacement magnitude (colour) and direction (arrows), mm."""
    plt = _pyplot()
    import numpy as np

    fields = result.fields
    fig, ax = _field_axes(plt, ax)
    x0 = fields["grain_positions_initial_m"] * 1e3
    u = fields["grain_displacement_m"] * 1e3
    mag = np.hypot(u[:, 0], u[:, 1])
    sc = ax.scatter(x0[:, 0], x0[:, 1], c=mag, s=6, cmap="magma_r", vmin=0)
    if mag.max() > 0:
        step = max(1, int(np.sqrt(len(mag)) // 25))
        m = result.network.n + 1
        pick = np.arange(len(mag)).reshape(m, m)[::step, ::step].ravel()
        ax.quiver(
            x0[pick, 0],
            x0[pick, 1],
            u[pick, 0],
            u[pick, 1],
            color="tab:blue",
            angles="xy",
            scale_units="xy",
            scale=mag.max() / (1.5 * step * 2.0),
            width=0.003,
        )
    s = result.summary
    title = (
        title or f"{s['case_id']}: grain displacement (max {1e3 * s['max_displacement_m']:.3g} mm)"
    )
    return _finish_field(fig, ax, sc, title, "|u| (mm)")


def history_plot(result, title=None):
    """Inlet pressure and largest grain displacement against injected volume."""
    plt = _pyplot()
    import numpy as np

    h = result.history
    s = result.summary
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.0, 5.2), sharex=True)
    v = h["injected_volume_m3"].to_numpy() * 1e6
    a1.plot(v, h["inlet_pressure_Pa"].to_numpy() / 1e3, lw=1.0, color="tab:red")
    a1.set_ylabel("inlet pressure (kPa)")
    a1.grid(True, lw=0.3, alpha=0.5)
    u = h["max_displacement_m"].to_numpy() * 1e3
    a2.plot(v, u, lw=1.0, color="tab:blue")
    a2.axhline(
        1e3 * s["deformation_threshold_m"],
        color="k",
        lw=0.8,
        ls="--",
        label="deformation threshold (10 % of d)",
    )
    a2.set_ylabel("max |u| (mm)")
    a2.set_xlabel("injected volume (ml)")
    a2.grid(True, lw=0.3, alpha=0.5)
    a2.legend(loc="upper left", frameon=False)
    if not np.any(u > 0):
        a2.set_ylim(0, 2e3 * s["deformation_threshold_m"])
    fig.suptitle(title or f"{s['case_id']} on backend {s['backend']}")
    return fig


def run_figures(result, folder) -> dict:
    """The three PNG figures of a run in ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = {
        "invasion": save(invasion_map(result), folder / "invasion.png"),
        "displacement": save(displacement_map(result), folder / "displacement.png"),
        "history": save(history_plot(result), folder / "history.png"),
    }
    return out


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


def _grain_panel(fig, ax, x0, values, title: str, shrink: float = 0.75, **scatter):
    """Grains at their initial places (mm) coloured by ``values``, axes bare; returns
    the colour bar."""
    sc = ax.scatter(x0[:, 0], x0[:, 1], c=values, **scatter)
    ax.set_title(title, fontsize=8)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    return fig.colorbar(sc, ax=ax, shrink=shrink)


def field_panels(runs_dir, case_ids, table) -> Figure:
    """Final invasion pattern (top) and displacement magnitude (bottom) of several runs,
    read from their fields.npz."""
    import numpy as np

    plt = _pyplot()
    ids = list(case_ids)
    fig, axes = plt.subplots(2, len(ids), figsize=(2.6 * len(ids), 5.4), squeeze=False)
    for col, cid in enumerate(ids):
        f = np.load(Path(runs_dir) / cid / "fields.npz")
        n = round(np.sqrt(f["pore_status"].size))
        status = f["pore_status"].reshape(n, n).astype(float)
        img = np.where(status == 2, 1.0, np.where(status == 1, 0.5, 0.0))
        img = np.where(status == 3, 0.25, img)
        ax = axes[0, col]
        ax.imshow(img, origin="lower", cmap="Blues", vmin=0, vmax=1.2, interpolation="nearest")
        s = table.loc[cid]
        ax.set_title(f"{cid}  S = {float(s['saturation_at_breakthrough']):.2f}", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
        ax = axes[1, col]
        x0 = f["grain_positions_initial_m"] * 1e3
        u = np.hypot(*f["grain_displacement_m"].T) * 1e3
        title = f"max |u| {1e3 * float(s['max_displacement_m']):.3g} mm"
        cb = _grain_panel(fig, ax, x0, u, title, s=1.5, cmap="magma_r", vmin=0, shrink=0.7)
        cb.ax.tick_params(labelsize=6)
    fig.suptitle(
        "Invading fluid at breakthrough (dark: invaded, light: trapped) and "
        "grain displacement (mm)",
        fontsize=9,
    )
    return fig


def compare_fields(case_id: str, results: dict) -> Figure:
    """Final displacement magnitude on each backend and its difference from the first."""
    import numpy as np

    plt = _pyplot()
    names = list(results)
    k = len(names)
    fig, axes = plt.subplots(1, 2 * k - 1, figsize=(3.3 * (2 * k - 1), 3.4), squeeze=False)
    ref = results[names[0]].fields["grain_displacement_m"]
    x0 = results[names[0]].fields["grain_positions_initial_m"] * 1e3
    vmax = max(np.hypot(*r.fields["grain_displacement_m"].T).max() for r in results.values())
    for col, name in enumerate(names):
        u = results[name].fields["grain_displacement_m"]
        mag = np.hypot(*u.T) * 1e3
        title = f"{name}: |u| (max {mag.max():.3g} mm)"
        cb = _grain_panel(
            fig, axes[0, col], x0, mag, title, s=4, cmap="magma_r", vmin=0, vmax=vmax * 1e3
        )
        cb.set_label("mm", fontsize=7)
    for j, name in enumerate(names[1:], start=k):
        d = np.hypot(*(results[name].fields["grain_displacement_m"] - ref).T) * 1e3
        title = f"|u_{name} − u_{names[0]}|"
        _grain_panel(fig, axes[0, j], x0, d, title, s=4, cmap="viridis").set_label("mm", fontsize=7)
    fig.suptitle(f"{case_id}: final grain displacements by backend", fontsize=9)
    return fig


def speed_accuracy_chart(table) -> Figure:
    """Log wall time against log error, a marker per method, a panel per case and
    family, each panel's Pareto front drawn."""
    import numpy as np

    from .speed_accuracy import ERROR_FLOOR

    plt = _pyplot()
    t = table[table["failed"] == ""]
    panels = list(t.groupby(["family", "case"], sort=False))
    ncol = min(4, len(panels))
    nrow = int(np.ceil(len(panels) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.3 * nrow + 1.2), squeeze=False)
    methods = list(dict.fromkeys(t["method"]))
    markers = "osD^vP*Xph<>8H"
    cmap = plt.get_cmap("tab20")
    style = {m: (markers[i % len(markers)], cmap(i % 20)) for i, m in enumerate(methods)}
    for ax, ((family, case), grp) in zip(axes.ravel(), panels, strict=False):
        err = np.maximum(grp["error"].to_numpy(dtype=float), ERROR_FLOOR)
        wall = grp["wall_s"].to_numpy(dtype=float)
        for m, w, e in zip(grp["method"], wall, err, strict=True):
            mk, col = style[m]
            ax.scatter(w, e, marker=mk, color=col, s=40, edgecolors="k", linewidths=0.4, zorder=3)
        front = grp["pareto"].to_numpy(dtype=bool)
        order = np.argsort(wall[front])
        ax.plot(wall[front][order], err[front][order], "k--", lw=0.8, zorder=2)
        ax.set_xscale("log")
        ax.set_yscale("log")
        regime = grp["regime"].iloc[0]
        ax.set_title(f"{case} ({regime}), {family} family, n = {grp['n'].iloc[0]}", fontsize=8)
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel("error vs reference")
        ax.axhline(0.05, color="grey", lw=0.5, ls=":")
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
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=7, frameon=False)
    fig.suptitle(
        "Speed against accuracy (error: worst of max |u|, RMSD, saturation, "
        "P_max, invaded set; floor 1e-7)",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0.12, 1, 0.96))
    return fig
