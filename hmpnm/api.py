"""The library's main calls: ``run`` (one coupled case) and its result.

The CLI is a thin layer over these.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from . import dimensionless as dl
from .backends import get as get_backend
from .backends.base import pack_spec
from .case import Case
from .coupling import CoupledOutcome, CouplingPolicy, couple
from .errors import CaseError
from .flow import DynamicDrainage, QuasiStaticDrainage, permeability
from .network import Network, from_case
from .physics import displacement_rmsd

#: Deformation occurred when the run's largest grain displacement reaches this
#: fraction of the grain diameter (the paper's 10 %: 0.2 mm for a = 1 mm).
DEFORMATION_FRACTION = 0.1


def resolve_case(case: Case | str | Path) -> Case:
    """A Case from a Case, a shipped id (``"S17"``) or a TOML path."""
    if isinstance(case, Case):
        return case
    from .cases import resolve

    return resolve(case)


#: The [run] settings that :func:`run` and :func:`hmpnm.sweep.sweep` take as keywords.
RUN_OVERRIDES = (
    "backend",
    "flow_mode",
    "coupling_every",
    "coupling_pressure_tol_Pa",
    "max_events",
    "fidelity",
)


def with_overrides(case: Case, **run: Any) -> Case:
    """``case`` with [run] settings replaced where the value is not None."""
    changes = {f"run.{k}": v for k, v in run.items() if v is not None}
    return case.replace(**changes) if changes else case


@dataclass
class RunResult:
    """Everything one run produced."""

    case: Case
    network: Network
    summary: dict[str, Any]
    outcome: CoupledOutcome
    fields: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def history(self):
        import pandas as pd

        return pd.DataFrame(self.outcome.history)

    def write(self, out: str | Path, figures: bool = True, vtk: bool = True) -> dict[str, Path]:
        """Write summary.json, history.csv, fields.npz, vtk/ and figures/ into ``out``."""
        from .outputs import write_run

        return write_run(self, Path(out), figures=figures, vtk=vtk)


def drainage_inputs(case: Case) -> dict[str, float]:
    """The case's fluid and injection inputs as the drainage engines' keywords (SI)."""
    f = case.fluids
    return {
        "interfacial_tension": f.interfacial_tension_N_per_m,
        "invading_viscosity": f.invading_viscosity_Pa_s,
        "defending_viscosity": f.defending_viscosity_Pa_s,
        "contact_angle": f.contact_angle_rad,
        "rate": case.injection.rate_m3_per_s,
    }


def make_engine(case: Case, network: Network, conductance_tol: float = 0.0):
    """The flow stepper of the case's flow mode."""
    inputs = drainage_inputs(case)
    if case.run.flow_mode == "quasi-static":
        del inputs["invading_viscosity"], inputs["defending_viscosity"]  # capillary only
        return QuasiStaticDrainage(network, **inputs)
    return DynamicDrainage(network, **inputs, conductance_tol=conductance_tol)


def run(
    case: Case | str | Path,
    backend: str | None = None,
    *,
    flow_mode: str | None = None,
    coupling_every: int | None = None,
    coupling_pressure_tol_Pa: float | None = None,
    max_events: int | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    save_every: int | None = None,
    backend_options: dict[str, Any] | None = None,
    conductance_tol: float = 0.0,
    fidelity: str | None = None,
    refine_coupling: bool = True,
    out: str | Path | None = None,
) -> RunResult:
    """Run one case to breakthrough on a mechanics backend (default: the case's,
    "spring" unless it says otherwise) and return its :class:`RunResult`.

    Keyword arguments override the case's [run] settings.  With ``out`` the
    outputs are also written there.  ``fidelity="auto"`` lets
    :mod:`hmpnm.fidelity` choose flow mode, backend and coupling.  With
    ``refine_coupling`` a too-coarse coupling interval is halved as the run goes.
    """
    case = with_overrides(
        resolve_case(case),
        backend=backend,
        flow_mode=flow_mode,
        coupling_every=coupling_every,
        coupling_pressure_tol_Pa=coupling_pressure_tol_Pa,
        max_events=max_events,
        fidelity=fidelity,
    )
    if case.run.fidelity == "auto":
        return _run_auto(
            case,
            progress=progress,
            save_every=save_every,
            backend_options=backend_options,
            conductance_tol=conductance_tol,
            out=out,
        )
    t_start = time.perf_counter()
    cls = get_backend(case.run.backend)
    if not cls.available():  # before any numerics (the first flow engine compiles kernels)
        from .errors import BackendUnavailable

        raise BackendUnavailable(
            f"backend {case.run.backend!r} is not available here: {cls.unavailable_reason()}"
        )
    if case.run.coupling_every is None:
        case = case.replace(**{"run.coupling_every": cls.default_coupling_every})
    policy = CouplingPolicy(
        every=case.run.coupling_every,
        pressure_tol=case.run.coupling_pressure_tol_Pa,
        refine=refine_coupling,
    )
    network = from_case(case)
    engine = make_engine(case, network, conductance_tol)
    spec = pack_spec(network, case)
    with cls(**(backend_options or {})) as be:
        outcome = couple(
            network,
            engine,
            be,
            spec,
            policy=policy,
            max_events=case.run.max_events,
            save_every=save_every,
            progress=progress,
        )
    wall = time.perf_counter() - t_start
    summary = summarize(case, network, engine, outcome, wall)
    fields = final_fields(network, outcome)
    result = RunResult(case=case, network=network, summary=summary, outcome=outcome, fields=fields)
    if out is not None:
        result.write(out)
    return result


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
        "pore_volume_m3": network.pore_volume,
    }


def summarize(
    case: Case, network: Network, engine: Any, outcome: CoupledOutcome, wall_s: float
) -> dict[str, Any]:
    """summary.json's content: inputs, dimensionless numbers, outcomes, costs."""
    k = permeability(network)
    numbers = dl.numbers(case, permeability=k)
    hist = outcome.history
    p_max = max((r["inlet_pressure_Pa"] for r in hist), default=0.0)
    a = case.grains.radius_m
    threshold = DEFORMATION_FRACTION * 2.0 * a
    e_grain = dl.stiffness(
        case.grains.effective_modulus_Pa, a, case.grains.confining_stress_Pa, "grain"
    )
    e_medium = dl.stiffness(
        case.grains.effective_modulus_Pa, a, case.grains.confining_stress_Pa, "medium"
    )
    last = hist[-1] if hist else {}
    return {
        "hmpnm_version": __version__,
        "case_id": case.case_id,
        "description": case.description,
        "input_hash": case.input_hash(),
        "inputs": case.to_dict(),
        "backend": case.run.backend,
        "flow_mode": case.run.flow_mode,
        "coupling": {
            "every_events": case.run.coupling_every,
            "pressure_tol_Pa": case.run.coupling_pressure_tol_Pa,
        },
        "network": {
            "n": network.n,
            "domain": network.domain,
            "pores": network.n_pores,
            "throats": network.n_throats,
            "grains": network.n_particles,
            "spacing_m": network.spacing,
            "permeability_m2": k,
        },
        "dimensionless": numbers,
        "breakthrough": outcome.breakthrough,
        "stop_reason": outcome.stop_reason,
        "events": len(hist),
        "coupling_steps": outcome.coupling_steps,
        "saturation_at_breakthrough": last.get("saturation", math.nan)
        if outcome.breakthrough
        else math.nan,
        "final_saturation": last.get("saturation", math.nan),
        "injected_volume_m3": last.get("injected_volume_m3", 0.0),
        "time_s": last.get("time_s", 0.0),
        "P_max_Pa": p_max,
        "P_max_over_E": p_max / e_grain,
        "P_max_over_E_medium": p_max / e_medium,
        "max_displacement_m": outcome.max_displacement,
        "max_displacement_over_diameter": outcome.max_displacement / (2.0 * a),
        "deformation_threshold_m": threshold,
        "deformed": bool(outcome.max_displacement >= threshold),
        "fractured": bool(outcome.fractured),
        "max_overlap_m": outcome.max_overlap,
        "max_overlap_over_radius": outcome.max_overlap / a,
        # Hertz theory is for small overlaps; past a grain radius the answer is only
        # the model's, not a grain pack's.
        "overlap_beyond_radius": bool(outcome.max_overlap > a),
        "rearranged": bool(outcome.rearranged),
        "rearranged_at": outcome.rearranged_at,
        # Coupling steps that changed a throat radius by more than the bound: the
        # interval was too coarse there (and was halved, down to every event).
        "coupling_too_coarse": bool(outcome.coarse_steps and case.run.coupling_every > 1),
        "coupling_refinements": [c for c in outcome.coarse_steps if c["every"] > 1][:50],
        "coupling_every_final": outcome.final_every,
        "trapped_pores": int(np.count_nonzero(outcome.final.status == 3)),
        "invaded_pores": int(np.count_nonzero(outcome.final.status == 2)),
        "solver": {
            "flow_active_set_iterations": outcome.flow_iterations,
            "flow_factorizations": int(getattr(engine, "factorizations", 0)),
            "mechanics_iterations": outcome.mechanics_iterations,
        },
        "wall_time_s": {
            "total": wall_s,
            "flow": outcome.flow_s,
            "mechanics": outcome.mechanics_s,
        },
    }


def fluid_forces_at(case: Case, event: int | None = None):
    """Fluid forces on the grains (N, (Nq, 2)) of ``case`` run on the spring backend
    to filling event ``event`` (None: to breakthrough), and a note saying so."""
    from .physics import pore_forces

    result = run(case, backend="spring", max_events=event)
    net = result.network
    p = result.outcome.final.pressure
    forces = pore_forces(p, net.pore_particles, net.grain_radius, net.n_particles)
    last = result.summary["events"]
    note = (
        f"the pore pressures of {case.case_id} at filling event {last}"
        + (" (breakthrough)" if result.summary["breakthrough"] else "")
        + ", computed by hmpnm on the spring backend"
    )
    return forces, note


def render(
    case: Case | str | Path,
    backend: str = "yade",
    out: str | Path = "dem_input",
    event: int | None = None,
    standalone_steps: int = 20000,
) -> dict[str, Path]:
    """Write the standalone DEM input of ``case`` for ``backend`` into ``out``: the
    script or deck, and the fluid forces it applies (those of the spring run at
    ``event``, default breakthrough).  Returns the written paths."""
    import io

    from . import templates
    from .io import write_text

    case = resolve_case(case)
    if backend not in ("yade", "liggghts"):
        raise CaseError(f"render: backend {backend!r} has no DEM input; known: liggghts, yade")
    network = from_case(case)
    spec = pack_spec(network, case)
    forces, note = fluid_forces_at(case, event)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    if backend == "yade":
        text = templates.render_yade(
            spec, "standalone", case_id=case.case_id, script_name="scene.py",
            forces_file="forces.csv", forces_note=note, positions_file="positions.csv",
            yade_py_dir=_yade_dir(),
        )  # fmt: skip
        buf = io.StringIO()
        np.savetxt(buf, forces, header=f"fx_N fy_N per grain (J*(n+1)+I): {note}")
        paths["forces"] = write_text(out / "forces.csv", buf.getvalue())
        paths["script"] = write_text(out / "scene.py", text)
    else:
        files = templates.render_liggghts(
            spec, "standalone", case_id=case.case_id, deck_name="deck.in",
            forces_file="forces.in", forces_note=note, positions_file="positions.dump",
            standalone_steps=standalone_steps,
        )  # fmt: skip
        lines = [f"# fluid forces, N: {note}"]
        lines += [
            f"set atom {k + 1} property/atom fluidF {fx!r} {fy!r}"
            for k, (fx, fy) in enumerate(forces)
        ]
        paths["forces"] = write_text(out / "forces.in", "\n".join(lines) + "\n")
        paths["data"] = write_text(out / "lattice.data", files["data"])
        paths["deck"] = write_text(out / "deck.in", files["deck"])
    return paths


def _yade_dir() -> str:
    from .backends.yade import yade_py_dir

    return yade_py_dir() or "/usr/lib/x86_64-linux-gnu/yade-double/py"


def compare(
    case: Case | str | Path,
    backends: list[str],
    *,
    out: str | Path | None = None,
    coupling_every: int | None = None,
    progress: Callable[[str], None] | None = None,
    **run_options: Any,
) -> dict[str, Any]:
    """Run ``case`` on each backend with the same coupling interval and compare the
    grains' final displacement fields.  Returns {"table": DataFrame, "results": {...}}.

    The interval is ``coupling_every``, else the case's, else the largest default
    of the backends compared (so that only the mechanics differs).
    """
    import pandas as pd

    case = resolve_case(case)
    if not backends:
        raise CaseError("compare: name at least one backend")
    classes = {b: get_backend(b) for b in backends}
    every = coupling_every or case.run.coupling_every
    if every is None:
        every = max(cls.default_coupling_every for cls in classes.values())
    results = {}
    for b in backends:
        if progress:
            progress(b)
        results[b] = run(case, backend=b, coupling_every=every, **run_options)
    ref = results[backends[0]]
    u_ref = ref.fields["grain_displacement_m"]
    umax_ref = float(np.hypot(*u_ref.T).max())
    rows = []
    for b, r in results.items():
        s = r.summary
        u = r.fields["grain_displacement_m"]
        rmsd = displacement_rmsd(u, u_ref)
        rows.append(
            {
                "backend": b,
                "coupling_every": every,
                "max_displacement_m": s["max_displacement_m"],
                "final_max_displacement_m": float(np.hypot(*u.T).max()),
                f"rmsd_vs_{backends[0]}_m": rmsd,
                f"rmsd_over_max_u_{backends[0]}": rmsd / umax_ref if umax_ref > 0 else np.nan,
                "saturation": s["saturation_at_breakthrough"],
                "P_max_Pa": s["P_max_Pa"],
                "deformed": s["deformed"],
                "fractured": s["fractured"],
                "rearranged": s["rearranged"],
                "events": s["events"],
                "coupling_steps": s["coupling_steps"],
                "wall_s": s["wall_time_s"]["total"],
                "mechanics_s": s["wall_time_s"]["mechanics"],
            }
        )
    table = pd.DataFrame(rows).set_index("backend")
    info: dict[str, Any] = {"table": table, "results": results}
    if out is not None:
        from . import figures
        from .io import atomic_path

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        with atomic_path(out / "compare.csv") as tmp:
            table.to_csv(tmp)
        info["figure"] = figures.save(
            figures.compare_fields(case.case_id, results), out / "compare.png"
        )
        info["csv"] = out / "compare.csv"
    return info


def _run_auto(case: Case, **kw: Any) -> RunResult:
    """fidelity "auto": run the least model, check a rigid choice, escalate if needed."""
    from .fidelity import DEFAULT, choose, spring_changes
    from .physics import force_matrix

    out = kw.pop("out")
    t0 = time.perf_counter()
    chosen, record, tol = choose(case)
    tol = max(tol, kw.pop("conductance_tol"))
    result = run(chosen, conductance_tol=tol, **kw)
    if record["backend"] == "rigid":
        # One-way check: the spring pack under each saved pressure field of the run.
        from .backends.spring import SpringBackend

        net = result.network
        spec = pack_spec(net, chosen)
        fmat = force_matrix(net.pore_particles, net.grain_radius, net.n_particles)
        u_est = 0.0
        with SpringBackend() as be:
            be.build(spec)
            for snap in result.outcome.snapshots:
                be.apply_forces((fmat @ snap.pressure).reshape(2, -1).T)
                be.solve()
                u_est = max(u_est, float(np.hypot(*(be.positions() - spec.positions).T).max()))
        threshold = result.summary["deformation_threshold_m"]
        record["rigid_check_max_displacement_m"] = u_est
        if u_est > DEFAULT.rigid_check_fraction * threshold:
            record["escalated"] = (
                f"one-way spring estimate {u_est:.3g} m > {DEFAULT.rigid_check_fraction:g} × "
                f"the deformation threshold: rerun on spring"
            )
            changes = spring_changes(case)
            chosen = chosen.replace(**changes)
            record.update(
                backend="spring",
                coupling_every=changes["run.coupling_every"],
                coupling_pressure_tol_Pa=changes["run.coupling_pressure_tol_Pa"],
                conductance_tol=max(tol, DEFAULT.conductance_tol),
            )
            result = run(chosen, conductance_tol=record["conductance_tol"], **kw)
    record["wall_s"] = time.perf_counter() - t0
    result.summary["fidelity"] = record
    result.summary["wall_time_s"]["total"] = record["wall_s"]
    if out is not None:
        result.write(out)
    return result
