"""The staggered loop itself: one flow event, then, when due, one mechanics step."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from ..backends.base import Backend, PackSpec, SolveInfo
from ..errors import CaseError, FlowDidNotConverge, MechanicsDidNotConverge
from ..network import Network
from ..network import rebuild as rebuild_network
from ..packs.retriangulate import rebuild_reason
from ..physics.validity import following_limits, mechanics_reasons
from .outcome import CoupledOutcome, FloatArray, Snapshot
from .policy import CouplingPolicy, RebuildPolicy
from .rules import MIN_RADIUS_FRACTION, carried_events, radius_rule, volume_rule

#: Provisional solves in one event before a pack that keeps moving is called unstable.
FLOWING_RESOLVES = 40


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
    """Run ``engine`` (a drainage stepper) to breakthrough (or ``policy``'s stop
    volume) with ``backend``'s mechanics, coupled by ``policy``.  ``backend`` must
    be open (context).  With ``moving_volumes`` every mechanics solve also gives the
    engine new pore volumes (:func:`~hmpnm.physics.pore.moving_pore_volumes`: each
    cell from its grains).
    With ``rebuild`` (:class:`RebuildPolicy`) the network follows the grains: the
    loop then runs on the rebuilt networks and their engines (``engine`` must have
    ``continued_on``, as :class:`~hmpnm.flow.DynamicDrainage` has)."""
    if rebuild is not None and not hasattr(engine, "continued_on"):
        raise CaseError("coupling: rebuilding the network needs the dynamic flow engine")
    loop = _Loop(network, engine, backend, spec, policy, save_every, moving_volumes, rebuild)
    while not loop.engine.done:
        if loop.engine.events >= max_events:
            loop.out.stop_reason = f"max_events = {max_events} reached before breakthrough"
            break
        events_before = loop.engine.events
        try:
            ev = loop.flow_event()
        except FlowDidNotConverge as exc:
            if loop.out.mechanics_stopped_at is None:
                raise
            # the grains held where the run left the model's validity (a grain moved
            # diameters, overlaps past Hertz's range) can give the fixed network a
            # geometry the flow cannot solve on: the run ends there, outside validity
            # already, the flow's failure named
            partial = loop.engine.events > events_before  # (a pore filled, then it failed)
            loop.out.stop_reason = (
                f"the flow failed on the grains held since the mechanics stopped at event "
                f"{loop.out.mechanics_stopped_at} ({loop.out.mechanics_stopped_reason}): "
                f"FlowDidNotConverge: {exc}"
                + ("; the final state holds the pore that event filled" if partial else "")
            )
            break
        coupled = loop.mechanics_due()
        if coupled:
            info = loop.solve_mechanics(ev)
            loop.follow_grains(ev)
            loop.follow_network(ev)
            while info.details.get("provisional"):
                info = loop.follow_flowing(ev, info)
            loop.take_totals(ev, info)
            loop.stop_if_outside(ev)
        row = loop.history_row(ev, coupled)
        if progress is not None:
            progress(row)
        loop.save_step(ev)
        if loop.at_stop_volume:
            loop.out.stop_reason = (
                f"stop_volume_m3 = {policy.stop_volume:.6g} reached before breakthrough "
                f"(injected {ev.injected_volume:.6g} m³ at event {ev.index})"
            )
            break
    return loop.finish()


class _Loop:
    """The loop's state between events and its named steps (:func:`couple`)."""

    def __init__(
        self,
        network: Network,
        engine: Any,
        backend: Backend,
        spec: PackSpec,
        policy: CouplingPolicy,
        save_every: int | None,
        moving_volumes: bool,
        rebuild: RebuildPolicy | None,
    ) -> None:
        self.network, self.engine, self.backend = network, engine, backend
        self.policy, self.rebuild, self.moving_volumes = policy, rebuild, moving_volumes
        limits = policy.stop_outside_validity
        if rebuild is not None and limits is not None and getattr(backend, "follows_grains", True):
            limits = following_limits(limits)  # network and contacts follow: no travel limit
        self.limits = limits
        self.r0 = network.throat_radius.copy()
        self.r_min = MIN_RADIUS_FRACTION * 0.5 * network.grain_radius
        backend.build(spec)
        self.x0 = backend.positions()
        self.x = self.x0.copy()
        self.x_ref = self.x0  # the grain positions the network's throat radii are measured from
        self.radii = self.r0.copy()
        self.fmat = network.force_map
        self.radii_of = radius_rule(network, self.x_ref, self.r0, self.r_min)
        self.moved_volumes = volume_rule(network, self.x0) if moving_volumes else None
        self.deformable = backend.deformable and policy.hold_grains is None
        n_pores = network.n_pores
        self.save_every = save_every or max(1, n_pores // 40)
        self.invasion_event = np.full(n_pores, -1, dtype=np.int64)
        self.invasion_event[network.inlet] = 0
        self.out = CoupledOutcome(
            history=[],
            snapshots=[],
            final=None,
            initial_positions=self.x0,  # type: ignore[arg-type]
        )
        self.p_last_mech: FloatArray = np.zeros(n_pores)
        self.p_solved: FloatArray = self.p_last_mech
        self.since = 0
        self.every = policy.every
        # error-controlled interval: the events after a solve at which to predict motion
        self.adaptive = policy.motion_tol is not None
        self.next_check = 1
        self.f_solved: FloatArray | None = None  # the solved forces, after a rebuild
        self.f_applied: FloatArray | None = None  # the forces of the last solve, N
        self.r_step_bound = policy.max_radius_step * 0.5 * network.grain_radius
        self.max_u_now = 0.0
        self.open_now = 0
        self.flowing_solves = 0  # provisional solves in this event (follow_flowing)
        self.x_event: FloatArray = self.x.copy()
        backend.provisional_ok = (
            rebuild is not None and getattr(engine, "refresh_pressure", None) is not None
        )
        self.mech_its = 0
        self.mech_wall = 0.0
        self.at_stop_volume = False  # this event reached the policy's stop volume
        self.out.snapshots.append(self.snapshot(0, 0.0))

    def snapshot(self, event: int, t: float) -> Snapshot:
        """The fields now, on the current network."""
        return Snapshot(
            event=event,
            time=t,
            pressure=self.engine.pressure.copy(),
            saturation=self.engine.saturation.copy(),
            status=self.engine.pore_status(),
            positions=self.x.copy(),
            throat_radius=self.radii.copy(),
            network=self.network,
            rebuild_count=len(self.out.rebuilds),
        )

    def flow_event(self) -> Any:
        """One filling event of the flow engine; its pressures computed when the
        mechanics, the peak tracking or a saved step will read them."""
        out, policy, engine = self.out, self.policy, self.engine
        t0 = time.perf_counter()
        # (with a stop volume: the event that reaches it is known only after it)
        want_p = (
            policy.track_peak_pressure
            or policy.stop_volume is not None
            or (
                self.deformable
                and out.mechanics_stopped_at is None
                and (
                    policy.needs_pressure_every_event
                    or self.since + 1 >= (self.next_check if self.adaptive else self.every)
                )
            )
        )
        ev = engine.step(want_pressure=want_p or (engine.events + 1) % self.save_every == 0)
        out.flow_s += time.perf_counter() - t0
        out.flow_iterations += ev.iterations
        self.invasion_event[ev.pore] = ev.index
        if policy.track_peak_pressure:
            peak = engine.pressure if out.peak_pressure is None else out.peak_pressure
            out.peak_pressure = np.maximum(peak, engine.pressure)
        self.since += 1
        stop = policy.stop_volume
        self.at_stop_volume = stop is not None and ev.injected_volume >= stop and not engine.done
        return ev

    def mechanics_due(self) -> bool:
        """Whether the mechanics is solved after this event: by the policy's interval
        or pressure tolerance, and always at the last event (breakthrough or the stop
        volume; unless the mechanics stopped)."""
        if not self.deformable or self.out.mechanics_stopped_at is not None:
            return False
        if self.policy.pressure_tol is not None:
            change = float(np.abs(self.engine.pressure - self.p_last_mech).max())
            due = change > self.policy.pressure_tol
        elif self.adaptive and self.since >= self.next_check:
            due = self.motion_due()
        else:
            due = self.since >= self.every and not self.adaptive
        return due or self.last_event

    @property
    def last_event(self) -> bool:
        """Whether the run ends with this event (breakthrough or the stop volume)."""
        return self.engine.done or self.at_stop_volume

    def motion_due(self) -> bool:
        """Predict, on the last solve's tangent, the grains' motion the pressure change
        since that solve causes; due past the tolerance, else the next check is placed
        where the prediction, extrapolated in events, would reach it (a quarter to
        twice as far as now).  A backend that cannot predict: the fixed interval from here."""
        t0 = time.perf_counter()
        if self.f_solved is None:
            df = self.fmat @ (self.engine.pressure - self.p_last_mech)
        else:  # a rebuild since the solve: its force map changed too
            df = self.fmat @ self.engine.pressure - self.f_solved
        du = self.backend.predict_motion(df.reshape(2, -1).T)
        self.out.mechanics_s += time.perf_counter() - t0
        if du is None:
            self.adaptive = False
            return self.since >= self.every
        self.out.motion_checks += 1
        predicted = float(np.hypot(du[:, 0], du[:, 1]).max())
        if not np.isfinite(predicted):
            raise MechanicsDidNotConverge(
                f"{self.backend.name}: the motion predicted at event {self.engine.events} "
                f"is not finite ({predicted})"
            )
        tol = self.policy.motion_tol * self.max_u_now  # type: ignore[operator]
        if predicted > tol:
            return True
        k = self.since
        reach = 0.8 * k * tol / predicted if predicted > 0 else float("inf")
        # (at least a quarter further: a prediction that creeps up to the tolerance
        # one event at a time would cost a check per event)
        self.next_check = int(min(2 * k, max(k + max(1, k // 4), reach)))
        return False

    def solve_mechanics(self, ev: Any) -> SolveInfo:
        """The backend's equilibrium under the fluid forces of the current pressures;
        a solve that neither converged nor showed lost stability raises."""
        t1 = time.perf_counter()
        backend = self.backend
        self.p_solved = self.engine.pressure
        self.f_solved = None
        if self.flowing_solves == 0:
            self.x_event = self.x.copy()
        forces = self.fmat @ self.p_solved
        backend.apply_forces(forces.reshape(2, -1).T)
        self.f_applied = forces
        try:
            info = backend.solve()
        except MechanicsDidNotConverge as exc:
            msg = f"at event {ev.index}: {exc}"
            raise MechanicsDidNotConverge(msg, history=exc.history) from exc
        if not info.converged and not info.details.get("provisional"):
            if not info.unstable:  # never a silent non-equilibrium state
                raise MechanicsDidNotConverge(
                    f"{backend.name}: the mechanics solve at event {ev.index} did "
                    f"not converge (residual {info.residual:.3g})"
                )
            self.out.limit_steps.append(int(ev.index))
        self.x = backend.positions()
        self.mech_wall = time.perf_counter() - t1
        self.out.mechanics_s += self.mech_wall
        return info

    def follow_flowing(self, ev: Any, info: SolveInfo) -> SolveInfo:
        """A solve whose grains kept moving (a provisional state, with a network that
        follows them): the flow's pressures on the moved grains, no pore filled, and
        the mechanics again from there.  After ``FLOWING_RESOLVES`` such solves in one
        event, or a grain carried the pack's side, the pack keeps flowing under the
        event's load: unstable, with the event."""
        self.flowing_solves += 1
        moved = float(np.hypot(*(self.x - self.x_event).T).max())
        if self.flowing_solves > FLOWING_RESOLVES or moved > self.network.side:
            detail = {
                "non_positive_pivots": 0,
                "load_fraction": 1.0,
                "limit_point": True,
                "relaxation_moved_radii": moved / float(np.min(self.network.particle_radius)),
                "relaxation_outcome": "flowed",
                "flow_resolves": self.flowing_solves - 1,
            }
            self.out.limit_steps.append(int(ev.index))
            details = {**info.details, "unstable": detail, "provisional": None}
            return replace(info, unstable=True, details=details)
        t0 = time.perf_counter()
        self.engine.refresh_pressure()
        self.out.flow_s += time.perf_counter() - t0
        self.out.flowing_solves += 1
        new = self.solve_mechanics(ev)
        self.follow_grains(ev)
        self.follow_network(ev)
        # the event's totals count every solve of the chain
        details = dict(new.details)
        for key in ("saddles_left", "stalls_settled", "dynamics_settled"):
            details[key] = info.details.get(key, 0) + new.details.get(key, 0)
        if "rearranged" in info.details and "rearranged" not in details:
            details["rearranged"] = info.details["rearranged"]
        return replace(
            new, iterations=info.iterations + new.iterations, details=details,
            rearranged=info.rearranged or new.rearranged,
        )  # fmt: skip

    def follow_grains(self, ev: Any) -> None:
        """Throat radii (and, with moving volumes, pore volumes) from the new grain
        positions, into the flow engine; an interval too coarse for the radii's change
        is reported and, with ``refine``, halved."""
        t2 = time.perf_counter()
        out, engine = self.out, self.engine
        new_radii = self.radii_of(self.x)
        dr = float(np.abs(new_radii - self.radii).max())
        # (a chain of solves within one event is grains that keep moving, not a coarse
        # interval: only the event's first solve is judged)
        if dr > self.r_step_bound and self.policy.pressure_tol is None and not self.flowing_solves:
            # (an error-controlled interval is reported, never halved: it sets itself)
            refine = self.policy.refine and not self.adaptive
            refined = max(1, self.every // 2) if refine else self.every
            out.coarse_steps.append(
                {
                    "event": ev.index,
                    "every": self.every,
                    "max_radius_change_m": dr,
                    "bound_m": self.r_step_bound,
                    "refined_to": refined,
                }
            )
            self.every = refined
        self.radii = new_radii
        engine.update_radii(self.radii)
        # After the last event the flow is over: the volumes stay those the last
        # event saw, so the saturation field agrees with the breakthrough value.
        if self.moved_volumes is not None and not self.last_event:
            vol = self.moved_volumes(self.x)
            engine.update_pore_volumes(vol)
            change = float(np.max(np.abs(vol / self.network.pore_volume - 1.0)))
            out.max_volume_change = max(out.max_volume_change, change)
        out.flow_s += time.perf_counter() - t2
        self.p_last_mech = self.p_solved.copy()

    def follow_network(self, ev: Any) -> None:
        """With a :class:`RebuildPolicy`: rebuild the network where the grains changed
        its triangulation (or strained a cell), carrying the flow state over."""
        rebuild = self.rebuild
        if rebuild is None or self.last_event:
            return
        network = self.network
        why = rebuild_reason(network.pack, network.cells, self.x_ref, self.x, strain=rebuild.strain)
        if why is None:
            return
        from ..flow.transfer import transfer_state
        from ..packs.overlap import overlap_areas

        t3 = time.perf_counter()
        out = self.out
        new = rebuild_network(
            network, self.x, self.radii, disorder=rebuild.disorder,
            seed=[rebuild.seed, len(out.rebuilds) + 1],
        )  # fmt: skip
        # (one overlap of old and new cells serves the state and the events)
        ov = overlap_areas(new.particle_coords, network.cells, new.cells)
        state = transfer_state(
            network, self.engine.state(), new, invaded_fraction=rebuild.invaded_fraction,
            overlaps=ov,
        )  # fmt: skip
        self.invasion_event = carried_events(new, self.invasion_event, state, ov)
        self.engine = self.engine.continued_on(new, state)
        self.network, self.x_ref = new, self.x.copy()
        self.r0, self.radii = new.throat_radius.copy(), new.throat_radius.copy()
        self.fmat = new.force_map
        self.radii_of = radius_rule(new, self.x_ref, self.r0, self.r_min)
        if self.moving_volumes:
            self.moved_volumes = volume_rule(new, self.x_ref)
        self.p_last_mech = state.pressure.copy()
        self.f_solved = self.f_applied  # what the backend holds, on the old force map
        out.rebuilds.append(
            {"event": ev.index, "reason": why, "pores": new.n_pores, "throats": new.n_throats}
        )
        out.flow_s += time.perf_counter() - t3

    def take_totals(self, ev: Any, info: SolveInfo) -> None:
        """The run's totals after a mechanics step: displacement, contacts, fracture,
        rearrangement and lost stability (with the event of its first sign)."""
        out = self.out
        # the next interval's first check: short of where this one ended
        self.next_check = max(1, int(0.8 * self.since))
        self.since = 0
        out.coupling_steps += 1
        self.mech_its = info.iterations
        self.flowing_solves = 0
        out.mechanics_iterations += info.iterations
        out.saddles_left += int(info.details.get("saddles_left", 0))
        out.stalls_settled += int(info.details.get("stalls_settled", 0))
        out.dynamics_settled += int(info.details.get("dynamics_settled", 0))
        u = np.hypot(*(self.x - self.x0).T)
        self.max_u_now = float(u.max())
        out.max_displacement = max(out.max_displacement, self.max_u_now)
        self.open_now = info.open_contacts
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

    def stop_if_outside(self, ev: Any) -> None:
        """Stop the mechanics past a lost stability or the model's validity limits."""
        out = self.out
        if out.unstable:
            # Past a lost stability no quasi-static state is an answer (the run is
            # outside the model's validity) and every further solve would be a
            # relaxation that does not settle: the grains stay at the last
            # equilibrium, the flow runs on to breakthrough.
            out.mechanics_stopped_at = int(ev.index)
            out.mechanics_stopped_reason = "the pack lost stability"
        elif self.limits is not None:
            why = mechanics_reasons(
                radius=self.network.grain_radius,
                domain_size=self.network.side,
                max_overlap=out.max_overlap,
                max_displacement=out.max_displacement,
                fractured=out.fractured,
                limits=self.limits,
            )
            if why:
                out.mechanics_stopped_at = int(ev.index)
                out.mechanics_stopped_reason = "; ".join(why)

    def history_row(self, ev: Any, coupled: bool) -> dict[str, Any]:
        """The event's row of the run's history (appended)."""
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
            "max_displacement_m": self.max_u_now,
            "open_contacts": self.open_now,
            "flow_iterations": ev.iterations,
            "mechanics_iterations": self.mech_its if coupled else 0,
            "mechanics_wall_s": self.mech_wall if coupled else 0.0,
        }
        self.out.history.append(row)
        return row

    def save_step(self, ev: Any) -> None:
        """Keep every ``save_every``-th event's fields (the last one :meth:`finish` keeps)."""
        if self.engine.events % self.save_every == 0 and not self.last_event:
            self.out.snapshots.append(self.snapshot(ev.index, ev.time))

    def finish(self) -> CoupledOutcome:
        """The outcome with its final step and end-of-run fields."""
        out, engine, snaps = self.out, self.engine, self.out.snapshots
        out.breakthrough = engine.breakthrough
        if engine.breakthrough:
            out.stop_reason = "breakthrough"
        last = out.history[-1] if out.history else {"event": 0, "time_s": 0.0}
        out.final = self.snapshot(int(last["event"]), float(last["time_s"]))
        if snaps[-1].event == out.final.event:  # stopped (max_events) right after a saved step
            snaps[-1] = out.final
        else:
            snaps.append(out.final)
        out.invasion_event = self.invasion_event
        out.final_every = self.every
        out.pore_volume = np.array(engine.volume, dtype=float)
        if self.rebuild is not None:
            out.network = self.network
        return out
