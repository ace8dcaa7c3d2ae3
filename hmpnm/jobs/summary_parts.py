"""The parts of a run's summary.json and fields.npz read off its network and its
coupled outcome alone (SI units)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..case import Case
from ..coupling import CoupledOutcome
from ..network import Network


def rebuild_summary(case: Case, outcome: CoupledOutcome, radii: np.ndarray) -> dict[str, Any]:
    """summary.json's "rebuild": the setting, the first 200 rebuilds, the final network,
    the largest grain travel at the end, max |x − x0| (m; over each grain's diameter),
    and the mechanics solves made on grains that kept moving within an event."""
    travel = np.hypot(*(outcome.final.positions - outcome.initial_positions).T)
    final = outcome.network
    return {
        "mode": case.run.rebuild,
        "strain": case.run.rebuild_strain,
        "count": len(outcome.rebuilds),
        "rebuilds": outcome.rebuilds[:200],
        "final_pores": None if final is None else final.n_pores,
        "final_throats": None if final is None else final.n_throats,
        "max_grain_travel_m": float(travel.max(initial=0.0)),
        "max_grain_travel_over_diameter": float((travel / (2.0 * radii)).max(initial=0.0)),
        "flowing_solves": outcome.flowing_solves,
    }


def pack_summary(network: Network) -> dict[str, Any]:
    """What summary.json says of the pack: its kind, the box, the generator's report
    (packing fraction, coordination number, rattlers, wall stresses)."""
    pack = network.pack
    if pack is None:
        return {}
    r = pack.radii
    return {
        "kind": pack.kind,
        "box_m": list(pack.box),
        "thickness_m": pack.thickness_m,
        "radius_min_m": float(r.min()),
        "radius_max_m": float(r.max()),
        **{k: v for k, v in pack.info.items()},
    }


def final_fields(network: Network, outcome: CoupledOutcome) -> dict[str, np.ndarray]:
    """The arrays of fields.npz (SI units)."""
    f = outcome.final
    return {
        "pore_coords_m": network.pore_coords,
        "throat_conns": network.throat_conns,
        "grain_positions_initial_m": outcome.initial_positions,
        "grain_positions_m": f.positions,
        "grain_displacement_m": f.positions - outcome.initial_positions,
        "throat_radius_initial_m": network.throat_radius,
        "throat_radius_m": f.throat_radius,
        "pore_pressure_Pa": f.pressure,
        "pore_saturation": f.saturation,
        "pore_status": f.status,
        "pore_trapped": f.status == 3,
        "pore_invasion_event": outcome.invasion_event,
        "pore_volume_initial_m3": network.pore_volume,
        "pore_volume_m3": outcome.pore_volume
        if outcome.pore_volume is not None
        else network.pore_volume,
        "grain_radius_m": network.particle_radius,
        "cell_indptr": network.cells.indptr,
        "cell_grains": network.cells.grains,
    }
