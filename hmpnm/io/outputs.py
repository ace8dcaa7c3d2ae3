"""A run's files: summary.json, history.csv, fields.npz, a VTK series, PNG figures.

Everything is written into a temporary folder beside the target and moved into
place at the end, so an interrupted write leaves no half-written output.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol
from xml.sax.saxutils import quoteattr

import numpy as np

from .atomic import write_json
from .outdir import replacing

if TYPE_CHECKING:
    import pandas as pd

    from ..coupling import CoupledOutcome, Snapshot
    from ..network import Network


class RunOutputs(Protocol):
    """What a run's files are written from (a :class:`hmpnm.RunResult`)."""

    network: Network
    summary: dict[str, Any]
    outcome: CoupledOutcome
    fields: dict[str, np.ndarray]

    @property
    def history(self) -> pd.DataFrame: ...


def write_run(
    result: RunOutputs,
    out: Path,
    figures: bool = True,
    vtk: bool = True,
    overwrite: bool = False,
) -> dict:
    """Write every output of ``result`` into the folder ``out``, whole or not at all;
    return their paths.  ``out`` must be new, empty, or (with ``overwrite``) an
    earlier run output (:func:`hmpnm.io.outdir.holding`)."""
    out = Path(out)
    with replacing(out, "run", overwrite=overwrite) as tmp:
        write_json(tmp / "summary.json", result.summary)
        result.history.to_csv(tmp / "history.csv", index=False)
        np.savez_compressed(tmp / "fields.npz", **result.fields)
        if vtk:
            write_vtk_series(
                tmp / "vtk",
                result.network,
                result.outcome.snapshots,
                result.outcome.initial_positions,
            )
        if figures:
            from . import figures as figs

            figs.run_figures(result, tmp / "figures")
    paths = {
        "summary": out / "summary.json",
        "history": out / "history.csv",
        "fields": out / "fields.npz",
    }
    if vtk:
        paths["vtk"] = out / "vtk" / "run.pvd"
    if figures:
        paths["figures"] = out / "figures"
    return paths


def snapshot_polydata(network: Network, snap: Snapshot, initial_positions: np.ndarray):
    """One step as a pyvista PolyData: pores and grains as points (vertex cells),
    throats as lines and the pore cells as polygons of their grains' current
    centres, with their fields (SI units).  ``kind`` is 0 for a pore, 1 for a grain;
    pore fields are NaN on grains and vice versa; the cell data of the polygons
    (``cell_*``) are their pore's.  The mesh is the snapshot's own network where it
    has one (a run that follows the grains rebuilds it: ``rebuild_count``, on every
    cell, says how many times before this step; ``throat_new`` marks a throat whose
    grain pair flanked none on the network ``network``)."""
    initial = network
    network = snap.network if snap.network is not None else network
    import pyvista as pv

    n_p, n_q = network.n_pores, network.n_particles
    pts = np.zeros((n_p + n_q, 3))
    pts[:n_p, :2] = network.pore_coords
    pts[n_p:, :2] = snap.positions
    verts = np.column_stack([np.ones(n_p + n_q, dtype=np.int64), np.arange(n_p + n_q)]).ravel()
    lines = np.column_stack(
        [np.full(network.n_throats, 2, dtype=np.int64), network.throat_conns]
    ).ravel()
    cells = network.cells
    sizes = np.diff(cells.indptr)
    polys = np.insert(n_p + cells.grains, cells.indptr[:-1], sizes)
    mesh = pv.PolyData(pts, verts=verts, lines=lines, faces=polys)
    nan_q = np.full(n_q, np.nan)
    nan_p = np.full(n_p, np.nan)
    mesh.point_data["kind"] = np.r_[np.zeros(n_p, dtype=np.int8), np.ones(n_q, dtype=np.int8)]
    mesh.point_data["pressure_Pa"] = np.r_[snap.pressure, nan_q]
    mesh.point_data["saturation"] = np.r_[snap.saturation, nan_q]
    mesh.point_data["status"] = np.r_[snap.status.astype(np.int8), -np.ones(n_q, dtype=np.int8)]
    disp = np.zeros((n_p + n_q, 3))
    disp[n_p:, :2] = snap.positions - initial_positions
    mesh.point_data["displacement_m"] = disp
    mesh.point_data["displacement_magnitude_m"] = np.r_[nan_p, np.hypot(*disp[n_p:, :2].T)]
    mesh.point_data["grain_radius_m"] = np.r_[nan_p, network.particle_radius]
    # vertex cells first, then lines, then polygons (VTK's order)
    n_lead, n_t = n_p + n_q, network.n_throats
    n_cells = n_lead + n_t + n_p
    throats = slice(n_lead, n_lead + n_t)
    pores = slice(n_lead + n_t, n_cells)
    for name, values, where in (
        ("throat_radius_m", snap.throat_radius, throats),
        ("throat_radius_initial_m", network.throat_radius, throats),
        ("cell_pressure_Pa", snap.pressure, pores),
        ("cell_saturation", snap.saturation, pores),
    ):
        full = np.full(n_cells, np.nan)
        full[where] = values
        mesh.cell_data[name] = full
    status = np.full(n_cells, -1, dtype=np.int8)
    status[pores] = snap.status
    mesh.cell_data["cell_status"] = status
    mesh.cell_data["rebuild_count"] = np.full(n_cells, snap.rebuild_count, dtype=np.int32)
    new = np.full(n_cells, -1, dtype=np.int8)
    new[throats] = _new_throats(initial, network)
    mesh.cell_data["throat_new"] = new
    return mesh


def _new_throats(initial: Network, network: Network) -> np.ndarray:
    """1 where a throat of ``network`` has a grain pair that flanked no throat of
    ``initial`` (opened by a rebuild), else 0."""
    if network is initial:
        return np.zeros(network.n_throats, dtype=np.int8)
    old = {tuple(p) for p in np.sort(initial.throat_particles, axis=1).tolist()}
    pairs = np.sort(network.throat_particles, axis=1).tolist()
    return np.array([tuple(p) not in old for p in pairs], dtype=np.int8)


def _write_vtp(mesh, path: Path) -> None:
    """A PolyData as a .vtp file: VTK writes into memory and Python writes the bytes,
    so a full disk is an OSError here, never a native abort inside VTK."""
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    writer = vtkXMLPolyDataWriter()
    writer.SetInputData(mesh)
    writer.SetDataModeToBinary()
    writer.SetWriteToOutputString(True)
    if not writer.Write():
        raise OSError(f"VTK could not serialize {path.name}")
    with open(path, "wb") as fh:
        fh.write(writer.GetOutputString().encode("ascii"))


def write_vtk_series(
    folder: Path, network: Network, snapshots: list[Snapshot], initial_positions: np.ndarray
) -> Path:
    """One .vtp per snapshot and a run.pvd collection (time in seconds) for ParaView;
    ``network`` is the run's initial one, each snapshot drawn on its own (ParaView
    takes a mesh that changes from one step to the next)."""
    folder.mkdir(parents=True, exist_ok=True)
    if snapshots and snapshots[0].network is not None:
        network = snapshots[0].network  # the initial network, whichever the caller has
    entries = []
    for k, snap in enumerate(snapshots):
        name = f"step_{k:04d}_event_{snap.event:06d}.vtp"
        _write_vtp(snapshot_polydata(network, snap, initial_positions), folder / name)
        entries.append((snap.time, name))
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    for t, name in entries:
        lines.append(f'    <DataSet timestep="{t:.9g}" group="" part="0" file={quoteattr(name)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    pvd = folder / "run.pvd"
    pvd.write_text("\n".join(lines))
    return pvd
