"""Fields of a run: invasion and displacement maps, histories, backend comparisons."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .style import pyplot, save

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _cell_polygons(positions, indptr, grains):
    """The pore cells as polygons (mm) of the grain centres, for a PolyCollection."""
    import numpy as np

    x = np.asarray(positions, dtype=float) * 1e3
    return [x[grains[indptr[k] : indptr[k + 1]]] for k in range(len(indptr) - 1)]


def _cell_map(ax, polygons, values, **kw):
    """Pore cells filled by ``values`` (NaN: not drawn); returns the collection."""
    import numpy as np
    from matplotlib.collections import PolyCollection

    v = np.asarray(values, dtype=float)
    keep = np.isfinite(v)
    coll = PolyCollection(
        [p for p, k in zip(polygons, keep, strict=True) if k],
        array=v[keep],
        edgecolors="none",
        **kw,
    )
    ax.add_collection(coll)
    ax.autoscale_view()
    return coll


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
    plt = pyplot()
    import numpy as np

    net = result.network
    fields = result.fields
    hist = result.outcome.history
    times = np.r_[0.0, [r["time_s"] for r in hist]]
    ev = fields["pore_invasion_event"]
    t_inv = np.where(ev >= 0, times[np.clip(ev, 0, len(times) - 1)], np.nan)
    fig, ax = _field_axes(plt, ax)
    # the cells of the pack as it stands at the end (its real, deformed geometry)
    polys = _cell_polygons(fields["grain_positions_m"], net.cells.indptr, net.cells.grains)
    trapped = np.asarray(fields["pore_trapped"], dtype=float)
    _cell_map(ax, polys, np.where(trapped > 0, 1.0, np.nan), cmap="Greys", clim=(0, 2.5))
    im = _cell_map(ax, polys, t_inv, cmap="viridis")
    x = fields["grain_positions_m"] * 1e3
    ax.plot(x[:, 0], x[:, 1], ".", ms=1.0, color="k", alpha=0.6)
    s = result.summary
    title = title or f"{s['case_id']}: invasion at breakthrough, S = {s['final_saturation']:.2f}"
    return _finish_field(fig, ax, im, title, "invasion time (s)")


def displacement_map(result, ax=None, title=None):
    """Grain displacement magnitude (colour) and direction (arrows), mm."""
    plt = pyplot()
    import numpy as np

    fields = result.fields
    fig, ax = _field_axes(plt, ax)
    x0 = fields["grain_positions_initial_m"] * 1e3
    u = fields["grain_displacement_m"] * 1e3
    mag = np.hypot(u[:, 0], u[:, 1])
    sc = ax.scatter(x0[:, 0], x0[:, 1], c=mag, s=6, cmap="magma_r", vmin=0)
    if mag.max() > 0:
        step = max(1, int(np.sqrt(len(mag)) // 25))
        net = result.network
        if net.is_lattice:
            m = net.n + 1
            pick = np.arange(len(mag)).reshape(m, m)[::step, ::step].ravel()
        else:
            pick = np.arange(0, len(mag), step * step)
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
    plt = pyplot()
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


def _grain_panel(fig, ax, x0, values, title: str, shrink: float = 0.75, **scatter):
    """Grains at their initial places (mm) coloured by ``values``, axes bare; returns
    the colour bar."""
    sc = ax.scatter(x0[:, 0], x0[:, 1], c=values, **scatter)
    ax.set_title(title, fontsize=8)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    return fig.colorbar(sc, ax=ax, shrink=shrink)


def field_panels(runs_dir, case_ids, table, folders: dict | None = None) -> Figure:
    """Final invasion pattern (top) and displacement magnitude (bottom) of several runs,
    read from their fields.npz (``folders`` maps a case id to its run folder's name)."""
    import numpy as np

    plt = pyplot()
    ids = list(case_ids)
    fig, axes = plt.subplots(2, len(ids), figsize=(2.6 * len(ids), 5.4), squeeze=False)
    for col, cid in enumerate(ids):
        f = np.load(Path(runs_dir) / (folders or {}).get(cid, cid) / "fields.npz")
        status = f["pore_status"].astype(float)
        img = np.where(status == 2, 1.0, np.where(status == 1, 0.5, 0.0))
        img = np.where(status == 3, 0.25, img)
        ax = axes[0, col]
        polys = _cell_polygons(f["grain_positions_m"], f["cell_indptr"], f["cell_grains"])
        _cell_map(ax, polys, img, cmap="Blues", clim=(0, 1.2))
        ax.set_aspect("equal")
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

    plt = pyplot()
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
