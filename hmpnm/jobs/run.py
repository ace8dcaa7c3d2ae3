"""``run``: one coupled case to breakthrough, its :class:`RunResult` and summary."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._version import __version__
from ..backends import get as get_backend
from ..backends import options_for
from ..backends.base import pack_spec
from ..case import Case, resolve
from ..coupling import CoupledOutcome, CouplingPolicy, RebuildPolicy, couple
from ..errors import BackendError, BackendUnavailable, CaseError, MechanicsDidNotConverge
from ..flow import DynamicDrainage, QuasiStaticDrainage, permeability
from ..io.outdir import holding
from ..network import Network, from_case
from ..physics import deformation_threshold, initial_contraction
from ..physics import dimensionless as dl
from ..physics.validity import DEFAULT_LIMITS, limits_for, validity_reasons
from . import fidelity, provenance
from .summary_parts import final_fields, pack_summary, rebuild_summary

#: The [run] settings that :func:`run` and :func:`hmpnm.jobs.sweep.sweep` take as keywords.
RUN_OVERRIDES = (
    "backend",
    "flow_mode",
    "coupling_every",
    "coupling_pressure_tol_Pa",
    "coupling_motion_tol",
    "max_events",
    "fidelity",
    "pore_volumes",
)


def with_overrides(case: Case, **run: Any) -> Case:
    """``case`` with [run] settings replaced where the value is not None."""
    changes = {f"run.{k}": v for k, v in run.items() if v is not None}
    return case.replace(**changes) if changes else case


@dataclass
class RunResult:
    """Everything one run produced.  ``network`` is the one ``fields`` are on: the
    final network (a run that follows the grains may have rebuilt it, [run] rebuild)."""

    case: Case
    network: Network
    summary: dict[str, Any]
    outcome: CoupledOutcome
    fields: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def history(self):
        import pandas as pd

        return pd.DataFrame(self.outcome.history)

    def write(
        self, out: str | Path, figures: bool = True, vtk: bool = True, overwrite: bool = False
    ) -> dict[str, Path]:
        """Write summary.json, history.csv, fields.npz, vtk/ and figures/ into the folder
        ``out``, whole or not at all.  ``out`` must be new or empty, or an earlier run
        output, replaced only with ``overwrite``; a folder of anything else is refused."""
        from ..io.outputs import write_run

        return write_run(self, Path(out), figures=figures, vtk=vtk, overwrite=overwrite)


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
    coupling_motion_tol: float | None = None,
    max_events: int | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    save_every: int | None = None,
    backend_options: dict[str, Any] | None = None,
    conductance_tol: float = 0.0,
    fidelity: str | None = None,
    refine_coupling: bool = True,
    out: str | Path | None = None,
    overwrite: bool = False,
    track_peak_pressure: bool = False,
    ready: Callable[[], None] | None = None,
    pore_volumes: str | None = None,
) -> RunResult:
    """Run one case to breakthrough (or [run] stop_volume_m3) on a mechanics backend
    (default: the case's, "contact" unless it says otherwise); its :class:`RunResult`.

    Keyword arguments override the case's [run] settings.  With ``out`` the
    outputs are also written there (checked before the run: a new or empty folder,
    or an earlier run output with ``overwrite``).  ``fidelity="auto"`` lets
    :mod:`hmpnm.jobs.fidelity` choose flow mode, backend and coupling.  With
    ``refine_coupling`` a too-coarse coupling interval is halved as the run goes.
    ``track_peak_pressure`` keeps every pore's largest pressure over the run
    (``result.outcome.peak_pressure``).  ``ready`` is called once the flow engine
    is built, before the first event (the CLI waits there for the step that
    :mod:`hmpnm.jobs.precompile` compiles in a child process).
    """
    case = with_overrides(
        resolve(case),
        backend=backend,
        flow_mode=flow_mode,
        coupling_every=coupling_every,
        coupling_pressure_tol_Pa=coupling_pressure_tol_Pa,
        coupling_motion_tol=coupling_motion_tol,
        max_events=max_events,
        fidelity=fidelity,
        pore_volumes=pore_volumes,
    )
    stamp = provenance.record(
        case,
        {
            "conductance_tol": conductance_tol,
            "refine_coupling": refine_coupling,
            "backend_options": backend_options,
            "save_every": save_every,
        },
    )
    with holding(out, "run", overwrite=overwrite):
        if case.run.fidelity == "auto":
            return _run_auto(
                case,
                stamp=stamp,
                progress=progress,
                save_every=save_every,
                backend_options=backend_options,
                conductance_tol=conductance_tol,
                out=out,
                overwrite=overwrite,
            )
        t_start = time.perf_counter()
        cls = get_backend(case.run.backend)
        if not cls.available():  # before any numerics (the first flow engine compiles kernels)
            raise BackendUnavailable(
                f"backend {case.run.backend!r} is not available here: {cls.unavailable_reason()}"
            )
        check_backend_pack(case, case.run.backend)
        if case.run.coupling_every is None:
            case = case.replace(**{"run.coupling_every": cls.default_coupling_every})
        policy = CouplingPolicy(
            every=case.run.coupling_every,
            pressure_tol=case.run.coupling_pressure_tol_Pa,
            motion_tol=case.run.coupling_motion_tol,
            refine=refine_coupling,
            track_peak_pressure=track_peak_pressure,
            hold_grains=hold_reason(case),
            stop_volume=case.run.stop_volume_m3,
        )
        network = from_case(case)
        engine = make_engine(case, network, conductance_tol)
        spec = pack_spec(network, case)
        if ready is not None:
            ready()
        # a sweep's or a comparison's options may be meant for another backend too
        with cls(**options_for(cls, backend_options)) as be:
            outcome = couple(
                network,
                engine,
                be,
                spec,
                policy=policy,
                max_events=case.run.max_events,
                save_every=save_every,
                progress=progress,
                moving_volumes=case.run.pore_volumes == "moving",
                rebuild=rebuild_policy(case),
            )
            settings = be.solver_settings()
        wall = time.perf_counter() - t_start
        summary = summarize(case, network, engine, outcome, wall, stamp)
        summary["solver"].update(settings)
        final = network if outcome.network is None else outcome.network  # where it ended
        result = RunResult(case, final, summary, outcome, final_fields(final, outcome))
        if out is not None:
            result.write(out, overwrite=overwrite)
        return result


def rebuild_policy(case: Case) -> RebuildPolicy | None:
    """The case's [run] rebuild as the coupling loop's policy (None: off); new throats
    draw their radii with the case's λ from its network seed."""
    if case.run.rebuild == "off":
        return None
    net = case.network
    return RebuildPolicy(disorder=net.disorder, seed=net.seed, strain=case.run.rebuild_strain)


def hold_reason(case: Case) -> str | None:
    """Why a case's mechanics is not solved (None: it is): a confining stress whose
    Hertz overlap alone is past the contact law's range (the validity limit) leaves
    no grain pack for any contact law to solve (S36 at n = 50: a relaxation of ten
    minutes on contact for a result outside the model's validity either way)."""
    g = case.grains
    h0 = initial_contraction(g.radius_m, g.effective_modulus_Pa, g.confining_stress_Pa)
    limit = DEFAULT_LIMITS.overlap_over_radius
    if h0 > limit * g.radius_m:
        return (
            f"the confining stress alone overlaps the grains by {h0 / g.radius_m:.3g} radii "
            f"(Hertz's range: ≤ {limit:g}): the grains are held, the flow runs alone"
        )
    return None


def check_backend_pack(case: Case, backend: str | None) -> None:
    """Refuse (CaseError, one line) a backend that cannot run on the case's pack; a name
    that is no backend is left to the check of the run's options, which names them."""
    try:
        cls = get_backend(backend or case.run.backend)
    except BackendError:
        return
    refusal = cls.refuses_pack(case.network.pack)
    if refusal:
        raise CaseError(refusal)


def summarize(
    case: Case,
    network: Network,
    engine: Any,
    outcome: CoupledOutcome,
    wall_s: float,
    stamp: dict[str, Any],
) -> dict[str, Any]:
    """summary.json's content: provenance (``stamp``, :func:`provenance.record`),
    inputs, dimensionless numbers, outcomes, costs."""
    k = permeability(network)
    numbers = dl.numbers(case, permeability=k)
    hist = outcome.history
    p_max = max((r["inlet_pressure_Pa"] for r in hist), default=0.0)
    a = case.grains.radius_m
    threshold = deformation_threshold(a)
    g = case.grains
    e_grain = dl.stiffness(g.effective_modulus_Pa, a, g.confining_stress_Pa, "grain")
    e_medium = dl.stiffness(g.effective_modulus_Pa, a, g.confining_stress_Pa, "medium")
    last = hist[-1] if hist else {}
    h0 = initial_contraction(a, g.effective_modulus_Pa, g.confining_stress_Pa)
    max_overlap = max(outcome.max_overlap, h0)
    f = outcome.final
    reasons = validity_reasons(
        radius=a,
        domain_size=network.side,
        max_overlap=max_overlap,
        max_displacement=outcome.max_displacement,
        fractured=outcome.fractured,
        inlet_pressure=[r["inlet_pressure_Pa"] for r in hist],
        unstable_at_event=outcome.unstable_at[0]["event"] if outcome.unstable_at else None,
        unstable_detail=outcome.unstable_at[0] if outcome.unstable_at else None,
        limits=limits_for(case.run.rebuild, get_backend(case.run.backend).follows_grains),
        arrays={
            "pore pressures": f.pressure,
            "saturation": f.saturation,
            "grain positions": f.positions,
            "throat radii": f.throat_radius,
            "inlet pressure history": [r["inlet_pressure_Pa"] for r in hist],
            "max |u| history": [r["max_displacement_m"] for r in hist],
        },
    )
    return {
        "hmpnm_version": __version__,
        "case_id": case.case_id,
        "description": case.description,
        **stamp,
        "inputs": case.to_dict(),
        "backend": case.run.backend,
        "flow_mode": case.run.flow_mode,
        "coupling": {
            "every_events": case.run.coupling_every,
            "pressure_tol_Pa": case.run.coupling_pressure_tol_Pa,
            "motion_tol": case.run.coupling_motion_tol,
            "motion_checks": outcome.motion_checks,
        },
        "pore_volumes": case.run.pore_volumes,
        "rebuild": rebuild_summary(case, outcome, network.particle_radius),
        "max_pore_volume_change": outcome.max_volume_change,
        "network": {
            "n": network.n,
            "domain": network.domain,
            "pores": network.n_pores,
            "throats": network.n_throats,
            "grains": network.n_particles,
            "spacing_m": network.spacing,
            "permeability_m2": k,
            "pack": pack_summary(network),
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
        "max_overlap_m": max_overlap,
        "max_overlap_over_radius": max_overlap / a,
        # Hertz theory is for small overlaps; past a grain radius the answer is only
        # the model's, not a grain pack's.
        "overlap_beyond_radius": bool(max_overlap > a),
        "valid": not reasons,
        "validity_reasons": reasons,
        "rearranged": bool(outcome.rearranged),
        "rearranged_at": outcome.rearranged_at,
        "unstable": bool(outcome.unstable),
        "unstable_at": outcome.unstable_at,
        # Coupling steps whose mechanics stopped at a limit point (no equilibrium
        # under the full load: the state kept is the last equilibrium reached).
        "mechanics_limit_steps": len(outcome.limit_steps),
        "mechanics_limit_events": outcome.limit_steps[:50],
        "mechanics_stopped_at_event": outcome.mechanics_stopped_at,
        "mechanics_stopped_reason": outcome.mechanics_stopped_reason,
        "mechanics_held": hold_reason(case),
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
            # radius updates whose conductances stayed within conductance_tol (kept)
            "flow_lagged_updates": int(getattr(engine, "lagged_updates", 0)),
            "mechanics_iterations": outcome.mechanics_iterations,
            "mechanics_saddles_left": outcome.saddles_left,
            "mechanics_stalls_settled": outcome.stalls_settled,
            "mechanics_dynamics_settled": outcome.dynamics_settled,
        },
        "wall_time_s": {
            "total": wall_s,
            "flow": outcome.flow_s,
            "mechanics": outcome.mechanics_s,
        },
    }


def _run_auto(case: Case, **kw: Any) -> RunResult:
    """fidelity "auto": run the least model the measured table allows, in the
    configuration measured (no coupling refinement), then climb the ladder where
    the run says it left its model: a rigid run whose one-way spring check moves
    grains, a contact run that turned unstable or did not converge, a spring or
    contact run whose mechanics stopped past the model's validity."""
    out, overwrite, stamp = kw.pop("out"), kw.pop("overwrite"), kw.pop("stamp")
    user_tol = kw.pop("conductance_tol")
    t0 = time.perf_counter()
    chosen, record, tol = fidelity.choose(case)
    rigid = record["rung"] == "rigid"
    result, why = _run_rung(chosen, record, max(tol, user_tol), rigid, kw)
    climbs = []
    while why is not None:
        table = fidelity.at_size(case.network.n, fidelity.model_errors()).rows
        regime = record["load_regime"]
        rung, config, _ = fidelity.measured_rung(regime, table, above=record["rung"])
        changes = fidelity.rung_changes(
            case, rung, config, dem_every=fidelity.dem_interval(regime, table)
        )
        chosen = chosen.replace(**changes)
        backend = changes["run.backend"]
        if rung == "dem" and backend not in fidelity.DEM_ENGINES:
            rung = backend  # no DEM engine installed
            why += f"; {fidelity.missing_dem()}, so {backend} runs in its place"
        tol = fidelity.conductance_tol(rung, config)
        climbs.append(f"{why}: rerun on {backend}")
        record.update(
            rung=rung,
            backend=backend,
            coupling_every=changes["run.coupling_every"],
            coupling_pressure_tol_Pa=changes.get("run.coupling_pressure_tol_Pa"),
            conductance_tol=tol,
        )
        if backend not in ("spring", "contact"):  # DEM: the top of the ladder
            result = run(chosen, conductance_tol=max(tol, user_tol), refine_coupling=False, **kw)
            break
        # each climb is to a strictly higher rung, so this ends
        result, why = _run_rung(chosen, record, max(tol, user_tol), False, kw)
    if climbs:
        record["escalated"] = "; ".join(climbs)
    record["wall_s"] = time.perf_counter() - t0
    # the run chosen is recorded here; the summary's own hash is of the request
    record["ran"] = {k: result.summary[k] for k in stamp}
    record["requested_run"] = case.to_dict()["run"]
    result.summary.update(stamp, fidelity=record)
    result.summary["wall_time_s"]["total"] = record["wall_s"]
    if out is not None:
        result.write(out, overwrite=overwrite)
    return result


def _run_rung(
    chosen: Case, record: dict[str, Any], tol: float, rigid: bool, kw: dict[str, Any]
) -> tuple[RunResult | None, str | None]:
    """Run one rung; (result, None) if it stays, (result or None, why) if it must climb."""
    try:
        result = run(
            chosen, conductance_tol=tol, track_peak_pressure=rigid, refine_coupling=False, **kw
        )
    except MechanicsDidNotConverge as exc:
        if record["rung"] != "contact" or fidelity.dem_engine() is None:
            raise
        return None, f"contact did not converge ({str(exc)[:120]})"
    if rigid:
        u_est = fidelity.rigid_check(result.network, chosen, [result.outcome.peak_pressure])
        record["rigid_check_max_displacement_m"] = u_est
        limit = fidelity.DEFAULT.rigid_check_fraction
        if u_est > limit * result.summary["deformation_threshold_m"]:
            return result, (
                f"one-way spring estimate {u_est:.3g} m > {limit:g} × the deformation threshold"
            )
    if record["rung"] == "contact" and result.summary.get("unstable"):
        if fidelity.dem_engine() is None:
            record["unstable_kept"] = "contact turned unstable and no DEM engine is installed"
            return result, None
        at = (result.summary.get("unstable_at") or [{}])[0].get("event")
        return result, f"contact turned unstable (a limit point, event {at})"
    stopped = result.summary.get("mechanics_stopped_at_event")
    if record["rung"] in ("spring", "contact") and stopped is not None:
        # its mechanics stopped past the model's validity (a grain left its
        # neighbours, an overlap past the contact law): no answer while a rung
        # above can give one
        if record["rung"] == "contact" and fidelity.dem_engine() is None:
            record["invalid_kept"] = "outside the model's validity and no DEM engine is installed"
            return result, None
        why = str(result.summary.get("mechanics_stopped_reason") or "")[:120]
        rung = record["rung"]
        return result, f"{rung} stopped past the model's validity at event {stopped} ({why})"
    return result, None
