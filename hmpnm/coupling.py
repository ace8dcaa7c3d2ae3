"""The staggered two-way coupling loop (MODEL.md §6).

flow event(s) → pore pressures → fluid forces → backend → grain positions →
throat radii (entry pressure, conductance) and, with ``moving_volumes``, pore
volumes → next event.  The loop knows the
:class:`~hmpnm.backends.base.Backend` protocol only, never which backend it
drives.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .backends.base import Backend, PackSpec
from .errors import CaseError, MechanicsDidNotConverge
from .network import Network
from .network import rebuild as rebuild_network
from .packs.geometry import cell_volumes
from .packs.retriangulate import rebuild_reason
from .physics.forces import throat_radius_rule
from .physics.pore import MIN_VOLUME_FRACTION, moving_volume_rule
from .physics.validity import (
    DEFAULT_LIMITS,
    ValidityLimits,
    following_limits,
    mechanics_reasons,
)

FloatArray = NDArray[np.float64]

#: Floor of the throat radius under compression, as a fraction of the mean radius a/2.
MIN_RADIUS_FRACTION = 0.01


@dataclass(frozen=True, kw_only=True)
class CouplingPolicy:
    """When to solve the mechanics.

    every: solve after every ``every``-th filling event; pressure_tol (Pa): if
    set, solve instead whenever some pore pressure changed by more than this
    since the last mechanics solve.  The last event is always coupled (unless the
    mechanics stopped, below).

    max_radius_step: a coupling step that changes some throat radius by more
    than this fraction of the mean radius a/2 is too coarse (the flow saw
    stale radii for the whole interval): it is reported, and with ``refine``
    the interval is halved from then on (down to every event).

    track_peak_pressure: keep every pore's largest pressure over all events (the
    flow engine then computes the full field at every event).

    hold_grains: why the mechanics is not solved at all (the grains stay where the
    backend built them, the flow runs alone), or None to solve it.

    stop_outside_validity: after the first mechanics solve whose grains are past
    these limits (:func:`~hmpnm.physics.validity.mechanics_reasons`) no further
    solve is made: the grains, throat radii and pore volumes stay those of that
    solve (the first state outside validity, which the run is flagged for) and
    the flow runs on alone to breakthrough.  Solving on would read radii off
    throats that a grain which left its neighbours no longer flanks, and the
    linear spring chains would carry the grains on without bound.  With a
    :class:`RebuildPolicy` and a backend whose contacts follow the grains
    (``follows_grains``: not "spring") these limits lose their grain-travel ones
    (:func:`~hmpnm.physics.validity.following_limits`).
    None: solve to the end regardless.
    """

    every: int = 1
    pressure_tol: float | None = None
    max_radius_step: float = 0.05
    refine: bool = True
    track_peak_pressure: bool = False
    hold_grains: str | None = None
    stop_outside_validity: ValidityLimits | None = DEFAULT_LIMITS

    def __post_init__(self) -> None:
        if self.every < 1:
            raise CaseError(f"coupling every = {self.every}: allowed range is [1, 1e9]")
        if self.pressure_tol is not None and not self.pressure_tol > 0:
            raise CaseError(
                f"coupling pressure_tol = {self.pressure_tol}: allowed range is (0, inf) Pa"
            )

    @property
    def needs_pressure_every_event(self) -> bool:
        return self.pressure_tol is not None or self.track_peak_pressure


@dataclass(frozen=True, kw_only=True)
class RebuildPolicy:
    """Follow the grains (issue 22): after a mechanics solve, rebuild the network from
    the grains' current positions where the triangulation changed, or some cell's
    area strained by more than ``strain`` since the last rebuild (None: only on a
    changed triangulation), and carry the flow state over
    (:func:`~hmpnm.flow.transfer.transfer_state`).  New throats draw their ξ from
    [``seed``, rebuild count] with ``disorder`` (the case's λ).  Off unless given:
    without it the loop is the one every landed result comes from."""

    disorder: float
    seed: int
    strain: float | None = None
    invaded_fraction: float = 0.5


@dataclass
class Snapshot:
    """The state after one event, for the VTK series and figures."""

    event: int
    time: float
    pressure: FloatArray
    saturation: FloatArray
    status: NDArray[np.int8]
    positions: FloatArray
    throat_radius: FloatArray
    network: Network | None = None
    """The network the fields are on (a rebuild changes it mid-run)."""
    rebuild_count: int = 0
    """How many rebuilds the run had made when this step was saved."""


@dataclass
class CoupledOutcome:
    """What the loop returns: per-event history rows and the run's totals."""

    history: list[dict[str, Any]]
    snapshots: list[Snapshot]
    final: Snapshot
    initial_positions: FloatArray
    coupling_steps: int = 0
    mechanics_iterations: int = 0
    flow_iterations: int = 0
    flow_s: float = 0.0
    mechanics_s: float = 0.0
    max_displacement: float = 0.0
    max_overlap: float = 0.0
    fractured: bool = False
    rearranged: bool = False
    rearranged_at: list[dict[str, Any]] = field(default_factory=list)
    unstable: bool = False
    """Some mechanics solve ended on an equilibrium that is not stable (backend
    "contact": a tangent stiffness that is not positive definite)."""
    unstable_at: list[dict[str, Any]] = field(default_factory=list)
    limit_steps: list[int] = field(default_factory=list)
    """Events whose mechanics solve stopped at a limit point (``converged`` False with
    ``unstable``): the state kept is the last equilibrium, short of the full load."""
    mechanics_stopped_at: int | None = None
    """The event after which the grains stayed where they were, because the pack had
    lost stability or left the model's validity (None: the mechanics ran to the end)."""
    mechanics_stopped_reason: str | None = None
    """Why the mechanics stopped at :attr:`mechanics_stopped_at`."""
    coarse_steps: list[dict[str, Any]] = field(default_factory=list)
    final_every: int = 1
    breakthrough: bool = False
    stop_reason: str = ""
    invasion_event: NDArray[np.int64] | None = None
    peak_pressure: FloatArray | None = None
    """Every pore's largest pressure over all events, Pa (with track_peak_pressure)."""
    pore_volume: FloatArray | None = None
    """The pore volumes at the end, m³ (the initial ones unless moving_volumes)."""
    max_volume_change: float = 0.0
    """The largest |V/V0 − 1| of any pore over the run (moving_volumes)."""
    rebuilds: list[dict[str, Any]] = field(default_factory=list)
    """With a :class:`RebuildPolicy`: each rebuild's event, reason, pores and throats."""
    network: Network | None = None
    """With a :class:`RebuildPolicy`: the network at the end (the snapshots before a
    rebuild are on the network of their time); None without one."""


def _volume_rule(network: Network, x0: NDArray[np.float64]) -> Callable:
    """Pore volumes that follow the grains, x (Nq, 2) m → (Np,) m³: the lattice's mirrored
    quadrilaterals (:func:`~hmpnm.physics.pore.moving_pore_volumes`, compiled:
    :func:`~hmpnm.physics.pore.moving_volume_rule`), or on any pack
    V = max(V0 + s·(Vc(x) − Vc(x0)), floor·V0) with Vc the cells' void volumes and s
    the pores' shares (1 but on a rebuilt lattice's mirror lines)."""
    if network.is_lattice:
        return moving_volume_rule(
            x0, network.pore_particles, network.pore_volume, network.pore_share,
            network.grain_radius, network.mirror_lines,
        )  # fmt: skip
    pack, cells, share = network.pack, network.cells, network.pore_share
    vc0 = cell_volumes(x0, pack.radii, cells, pack.thickness_m)
    v0 = network.pore_volume
    return lambda x: np.maximum(
        v0 + share * (cell_volumes(x, pack.radii, cells, pack.thickness_m) - vc0),
        MIN_VOLUME_FRACTION * v0,
    )


def _radius_rule(network: Network, x_ref: FloatArray, r0: FloatArray, r_min: float) -> Callable:
    """The network's throat radii as a function of the grain positions (m → m),
    :func:`~hmpnm.physics.forces.throat_radii` measured from ``x_ref``."""
    return throat_radius_rule(x_ref, network.throat_particles, network.throat_direction, r0, r_min)


def couple(
    network: Network,
    engine: Any,
    backend: Backend,
    spec: PackSpec,
    *,
    policy: CouplingPolicy,
    max_events: int,
    save_every: int | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    moving_volumes: bool = False,
    rebuild: RebuildPolicy | None = None,
) -> CoupledOutcome:
    """Run ``engine`` (a drainage stepper) to breakthrough with ``backend``'s
    mechanics, coupled by ``policy``.  ``backend`` must be open (context).  With
    ``moving_volumes`` every mechanics solve also gives the engine new pore volumes
    (:func:`~hmpnm.physics.pore.moving_pore_volumes`: each cell from its grains).
    With ``rebuild`` (:class:`RebuildPolicy`) the network follows the grains: the
    loop then runs on the rebuilt networks and their engines (``engine`` must have
    ``continued_on``, as :class:`~hmpnm.flow.DynamicDrainage` has)."""
    if rebuild is not None and not hasattr(engine, "continued_on"):
        raise CaseError("coupling: rebuilding the network needs the dynamic flow engine")
    limits = policy.stop_outside_validity
    if rebuild is not None and limits is not None and getattr(backend, "follows_grains", True):
        limits = following_limits(limits)  # network and contacts follow: no travel limit
    r0 = network.throat_radius.copy()
    r_min = MIN_RADIUS_FRACTION * 0.5 * network.grain_radius
    backend.build(spec)
    x0 = backend.positions()
    x = x0.copy()
    x_ref = x0  # the grain positions the network's throat radii are measured from
    radii = r0.copy()
    fmat = network.force_map
    radii_of = _radius_rule(network, x_ref, r0, r_min)
    moved_volumes = _volume_rule(network, x0) if moving_volumes else None
    deformable = backend.deformable and policy.hold_grains is None
    n_pores = network.n_pores
    save_every = save_every or max(1, n_pores // 40)
    invasion_event = np.full(n_pores, -1, dtype=np.int64)
    invasion_event[network.inlet] = 0

    hist: list[dict[str, Any]] = []
    snaps: list[Snapshot] = []
    out = CoupledOutcome(history=hist, snapshots=snaps, final=None, initial_positions=x0)  # type: ignore[arg-type]
    p_last_mech = np.zeros(n_pores)
    since = 0
    every = policy.every
    r_step_bound = policy.max_radius_step * 0.5 * network.grain_radius
    max_u_now = 0.0
    open_now = 0
    mech_its = 0
    mech_wall = 0.0

    def snapshot(event: int, t: float) -> Snapshot:
        return Snapshot(
            event=event,
            time=t,
            pressure=engine.pressure.copy(),
            saturation=engine.saturation.copy(),
            status=engine.pore_status(),
            positions=x.copy(),
            throat_radius=radii.copy(),
            network=network,  # the current one: a rebuild rebinds the name
            rebuild_count=len(out.rebuilds),
        )

    snaps.append(snapshot(0, 0.0))
    while not engine.done:
        if engine.events >= max_events:
            out.stop_reason = f"max_events = {max_events} reached before breakthrough"
            break
        t0 = time.perf_counter()
        want_p = policy.track_peak_pressure or (
            deformable
            and out.mechanics_stopped_at is None
            and (policy.needs_pressure_every_event or since + 1 >= every)
        )
        ev = engine.step(want_pressure=want_p or (engine.events + 1) % save_every == 0)
        out.flow_s += time.perf_counter() - t0
        out.flow_iterations += ev.iterations
        invasion_event[ev.pore] = ev.index
        if policy.track_peak_pressure:
            peak = engine.pressure if out.peak_pressure is None else out.peak_pressure
            out.peak_pressure = np.maximum(peak, engine.pressure)
        since += 1
        coupled = False
        if deformable and out.mechanics_stopped_at is None:
            if policy.pressure_tol is not None:
                due = float(np.abs(engine.pressure - p_last_mech).max()) > policy.pressure_tol
            else:
                due = since >= every
            if due or engine.done:
                t1 = time.perf_counter()
                p = engine.pressure
                forces = (fmat @ p).reshape(2, -1).T
                backend.apply_forces(forces)
                try:
                    info = backend.solve()
                except MechanicsDidNotConverge as exc:
                    raise MechanicsDidNotConverge(
                        f"at event {ev.index}: {exc}", history=exc.history
                    ) from exc
                if not info.converged:
                    if not info.unstable:  # never a silent non-equilibrium state
                        raise MechanicsDidNotConverge(
                            f"{backend.name}: the mechanics solve at event {ev.index} did "
                            f"not converge (residual {info.residual:.3g})"
                        )
                    out.limit_steps.append(int(ev.index))
                x = backend.positions()
                mech_wall = time.perf_counter() - t1
                out.mechanics_s += mech_wall
                t2 = time.perf_counter()
                new_radii = radii_of(x)
                dr = float(np.abs(new_radii - radii).max())
                if dr > r_step_bound and policy.pressure_tol is None:
                    refined = max(1, every // 2) if policy.refine else every
                    out.coarse_steps.append(
                        {
                            "event": ev.index,
                            "every": every,
                            "max_radius_change_m": dr,
                            "bound_m": r_step_bound,
                            "refined_to": refined,
                        }
                    )
                    every = refined
                radii = new_radii
                engine.update_radii(radii)
                # After breakthrough the flow is over: the volumes stay those the last
                # event saw, so the saturation field agrees with the breakthrough value.
                if moved_volumes is not None and not engine.done:
                    vol = moved_volumes(x)
                    engine.update_pore_volumes(vol)
                    change = float(np.max(np.abs(vol / network.pore_volume - 1.0)))
                    out.max_volume_change = max(out.max_volume_change, change)
                out.flow_s += time.perf_counter() - t2
                p_last_mech = p.copy()
                if rebuild is not None and not engine.done:
                    why = rebuild_reason(
                        network.pack, network.cells, x_ref, x, strain=rebuild.strain
                    )
                    if why is not None:
                        from .flow.transfer import transfer_state
                        from .packs.overlap import overlap_areas

                        t3 = time.perf_counter()
                        new = rebuild_network(
                            network,
                            x,
                            radii,
                            disorder=rebuild.disorder,
                            seed=[rebuild.seed, len(out.rebuilds) + 1],
                        )
                        # (one overlap of old and new cells serves the state and the events)
                        ov = overlap_areas(new.particle_coords, network.cells, new.cells)
                        state = transfer_state(
                            network,
                            engine.state(),
                            new,
                            invaded_fraction=rebuild.invaded_fraction,
                            overlaps=ov,
                        )
                        invasion_event = _carried_events(new, invasion_event, state, ov)
                        engine = engine.continued_on(new, state)
                        network, x_ref = new, x.copy()
                        r0, radii = new.throat_radius.copy(), new.throat_radius.copy()
                        fmat = network.force_map
                        radii_of = _radius_rule(network, x_ref, r0, r_min)
                        if moving_volumes:
                            moved_volumes = _volume_rule(network, x_ref)
                        p_last_mech = state.pressure.copy()
                        out.rebuilds.append(
                            {"event": ev.index, "reason": why, "pores": network.n_pores,
                             "throats": network.n_throats}
                        )  # fmt: skip
                        out.flow_s += time.perf_counter() - t3
                since = 0
                coupled = True
                out.coupling_steps += 1
                mech_its = info.iterations
                out.mechanics_iterations += info.iterations
                u = np.hypot(*(x - x0).T)
                max_u_now = float(u.max())
                out.max_displacement = max(out.max_displacement, max_u_now)
                open_now = info.open_contacts
                out.fractured |= info.fractured
                out.max_overlap = max(out.max_overlap, info.details.get("max_overlap_m", 0.0))
                if info.rearranged and not out.rearranged:
                    out.rearranged_at.append(
                        {"event": ev.index, "time": ev.time, **info.details.get("rearranged", {})}
                    )
                out.rearranged |= info.rearranged
                if info.unstable and not out.unstable:
                    out.unstable_at.append(
                        {"event": ev.index, "time": ev.time, **info.details.get("unstable", {})}
                    )
                out.unstable |= info.unstable
                if out.unstable:
                    # Past a lost stability no quasi-static state is an answer (the
                    # run is outside the model's validity) and every further solve
                    # would be a relaxation that does not settle: the grains stay
                    # at the last equilibrium, the flow runs on to breakthrough.
                    out.mechanics_stopped_at = int(ev.index)
                    out.mechanics_stopped_reason = "the pack lost stability"
                elif limits is not None:
                    why = mechanics_reasons(
                        radius=network.grain_radius,
                        domain_size=network.side,
                        max_overlap=out.max_overlap,
                        max_displacement=out.max_displacement,
                        fractured=out.fractured,
                        limits=limits,
                    )
                    if why:
                        out.mechanics_stopped_at = int(ev.index)
                        out.mechanics_stopped_reason = "; ".join(why)
        row = {
            "event": ev.index,
            "time_s": ev.time,
            "injected_volume_m3": ev.injected_volume,
            "inlet_pressure_Pa": ev.inlet_pressure,
            "saturation": ev.saturation,
            "filled_pore": ev.pore,
            "filling_pores": ev.filling,
            "newly_trapped": ev.newly_trapped,
            "coupled": coupled,
            "max_displacement_m": max_u_now,
            "open_contacts": open_now,
            "flow_iterations": ev.iterations,
            "mechanics_iterations": mech_its if coupled else 0,
            "mechanics_wall_s": mech_wall if coupled else 0.0,
        }
        hist.append(row)
        if progress is not None:
            progress(row)
        if engine.events % save_every == 0 and not engine.done:
            snaps.append(snapshot(ev.index, ev.time))
    out.breakthrough = engine.breakthrough
    if engine.breakthrough:
        out.stop_reason = "breakthrough"
    last = hist[-1] if hist else {"event": 0, "time_s": 0.0}
    out.final = snapshot(int(last["event"]), float(last["time_s"]))
    if snaps[-1].event == out.final.event:  # stopped (max_events) right after a saved step
        snaps[-1] = out.final
    else:
        snaps.append(out.final)
    out.invasion_event = invasion_event
    out.final_every = every
    out.pore_volume = np.array(engine.volume, dtype=float)
    if rebuild is not None:
        out.network = network
    return out


def _carried_events(new: Network, events: NDArray[np.int64], state, overlaps: tuple) -> NDArray:
    """Each invaded new pore's invasion event: that of the old pore it overlaps most
    (−1 elsewhere); ``overlaps`` the old and new cells' overlap areas."""
    ii, jj, aa = overlaps
    out = np.full(new.n_pores, -1, dtype=np.int64)
    best = np.zeros(new.n_pores)
    for i, j, a in zip(ii.tolist(), jj.tolist(), aa.tolist(), strict=True):
        if a > best[j]:
            best[j], out[j] = a, events[i]
    out[~state.invaded] = -1
    return out
