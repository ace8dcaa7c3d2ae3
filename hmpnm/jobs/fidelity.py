"""``fidelity="auto"``: the least model that answers "does it deform, and how much".

From a case's dimensionless numbers (MODEL.md §8) and the regime map:

- invasion percolation (quasi-static flow) when Ca is below ``ca_quasi_static``:
  viscous pressure drops are then far below the capillary ones and the
  dynamic engine would only reproduce IP's order, event for event;
- rigid grains when both Pc/Pfrac and Pv/Pfrac are far below the deformation
  bounds (by ``rigid_margin``) — and the run is then checked: one spring solve
  under every pore's largest pressure over the run (a running maximum kept at
  every event) must move no grain more than
  ``rigid_check_fraction`` of the deformation threshold, else the case is run
  again on the spring backend;
- the spring backend otherwise, its mechanics solved whenever some pore pressure
  moved by more than ``pressure_tol_factor`` × the capillary pressure 4γ/a since
  the last solve (every event in fast-changing runs, a few dozen solves in slow
  ones), with conductances refreshed past ``conductance_tol`` (the
  speed–accuracy data in docs/speed_accuracy.md: within ~1 % of every-event
  coupling in max |u| on the paper cases, 2–5× faster);
- a DEM backend only when the case asks for one (friction, rearrangement).

The choice and its reason go into summary.json under "fidelity".
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..backends import get as get_backend
from ..backends.base import pack_spec
from ..case import Case
from ..network import Network
from ..physics import dimensionless as dl
from ..physics import force_matrix


@dataclass(frozen=True, kw_only=True)
class AutoThresholds:
    """The thresholds of the automatic choice (defaults from the speed–accuracy study)."""

    ca_quasi_static: float = 1e-6
    rigid_margin: float = 1e-2
    rigid_check_fraction: float = 0.1
    spring_every: int = 10
    pressure_tol_factor: float = 3.0
    conductance_tol: float = 1e-2
    capillary_bound: float = dl.CAPILLARY_BOUND
    drag_bound: float = dl.DRAG_BOUND


DEFAULT = AutoThresholds()


def spring_changes(case: Case, t: AutoThresholds = DEFAULT) -> dict[str, Any]:
    """The run settings of the spring choice: mechanics solved whenever some pore
    pressure moved by more than ``pressure_tol_factor`` × Pc (4γ/a, Pa)."""
    pc = dl.capillary_pressure(case.fluids.interfacial_tension_N_per_m, case.grains.radius_m)
    return {
        "run.backend": "spring",
        "run.coupling_every": 1,
        "run.coupling_pressure_tol_Pa": t.pressure_tol_factor * pc,
    }


def choose(case: Case, t: AutoThresholds = DEFAULT) -> tuple[Case, dict[str, Any], float]:
    """The case to run under fidelity "auto", the record of the choice, and the
    conductance tolerance to run it with."""
    n = dl.numbers(case)
    pc, pv, ca = n["Pc_over_Pfrac"], n["Pv_over_Pfrac"], n["Ca"]
    changes: dict[str, Any] = {}
    reasons = []
    dem = case.run.backend in ("yade", "liggghts")
    if ca < t.ca_quasi_static:
        changes["run.flow_mode"] = "quasi-static"
        reasons.append(f"Ca = {ca:.3g} < {t.ca_quasi_static:g}: quasi-static invasion percolation")
    else:
        changes["run.flow_mode"] = "dynamic"
        reasons.append(f"Ca = {ca:.3g} ≥ {t.ca_quasi_static:g}: dynamic drainage")
    if dem:
        backend = case.run.backend
        reasons.append(f"backend {backend} asked for by the case: kept")
        tol = 0.0
    elif pc < t.rigid_margin * t.capillary_bound and pv < t.rigid_margin * t.drag_bound:
        backend = "rigid"
        reasons.append(
            f"Pc/Pfrac = {pc:.3g} and Pv/Pfrac = {pv:.3g} both below {t.rigid_margin:g} × their "
            "bounds: rigid grains (checked afterwards by one spring solve)"
        )
        tol = 0.0
    else:
        backend = "spring"
        changes.update(spring_changes(case, t))
        ptol = changes["run.coupling_pressure_tol_Pa"]
        reasons.append(
            f"Pc/Pfrac = {pc:.3g}, Pv/Pfrac = {pv:.3g}: spring backend, mechanics solved when a "
            f"pore pressure moved by > {ptol:.3g} Pa ({t.pressure_tol_factor:g} × 4γ/a), "
            f"conductance tolerance {t.conductance_tol:g}"
        )
        tol = t.conductance_tol
    changes["run.backend"] = backend
    changes["run.fidelity"] = "fixed"
    record = {
        "mode": "auto",
        "backend": backend,
        "flow_mode": changes["run.flow_mode"],
        "coupling_every": changes.get("run.coupling_every"),
        "coupling_pressure_tol_Pa": changes.get("run.coupling_pressure_tol_Pa"),
        "conductance_tol": tol,
        "reason": "; ".join(reasons),
        "thresholds": t.__dict__.copy(),
    }
    return case.replace(**changes), record, tol


def rigid_check(network: Network, case: Case, pressures: Iterable[np.ndarray]) -> float:
    """The largest grain displacement (m) of a one-way spring solve under each of
    the pore-pressure fields (Pa) of a rigid run: the check of a rigid choice."""
    spec = pack_spec(network, case)
    fmat = force_matrix(network.pore_particles, network.grain_radius, network.n_particles)
    u_est = 0.0
    with get_backend("spring")() as be:
        be.build(spec)
        for p in pressures:
            be.apply_forces((fmat @ p).reshape(2, -1).T)
            be.solve()
            u_est = max(u_est, float(np.hypot(*(be.positions() - spec.positions).T).max()))
    return u_est
