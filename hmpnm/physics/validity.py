"""When a run's answer is outside what the model can mean.

A result is kept but flagged (``"valid": false`` and the reasons in
summary.json, exit 3 from the CLI, counted apart by sweeps, the report and the
chart) when any of these holds:

- a value is NaN or infinite (pressures, positions, radii, saturation, history);
- a contact overlap exceeds the range of Hertz's law: more than
  ``overlap_over_radius`` grain radii (past it two grain centres are closer than
  1.5 radii — nothing of a small-strain contact law is left);
- the largest grain displacement exceeds ``displacement_over_domain`` of the
  domain's side: the lattice model is a small-strain model of a confined pack;
- a fractured pack (a contact opened) moved a grain by more than
  ``displacement_over_diameter_open`` grain diameters: the grain has left its
  lattice neighbours, so the throats it was supposed to flank no longer exist;
- the inlet pressure see-saws: ``oscillation_events`` or more consecutive
  event pairs jump by more than a factor ``oscillation_factor`` up then down
  (or down then up) — the coupled problem has no steady answer at that
  interval, only the staggered scheme's oscillation.

The limits are parameters; their defaults and the measurements behind them are
in docs/stability.md.

A run whose network follows the grains (``[run] rebuild``, issue 22) on a
backend whose contacts follow them too (contact, the DEM engines; not spring,
whose chains are the initial lattice's) has the limits of
:func:`following_limits`: the two grain-travel limits go, because they stood
for a network that could not follow — its throats read off grain pairs that a
travelled grain no longer flanks, its pores the cells of the initial positions,
a small-strain lattice — and a rebuilt network's throats and pores are those of
the current positions, whatever the travel.  What the rebuilt model still needs
stays: the overlap limit (Hertz's law, the contact model itself), finite
values, no see-saw, and a pack that keeps flowing under a fixed load (no
equilibrium: the relaxation moved its grains without settling) reported
unstable with its event.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True, kw_only=True)
class ValidityLimits:
    """Where the model's answer stops meaning anything (see the module docstring)."""

    overlap_over_radius: float = 0.5
    displacement_over_domain: float | None = 0.25
    """None: no limit (a network that follows the grains)."""
    displacement_over_diameter_open: float | None = 1.0
    """None: no limit (a network that follows the grains)."""
    oscillation_factor: float = 3.0
    oscillation_events: int = 5


DEFAULT_LIMITS = ValidityLimits()


def following_limits(limits: ValidityLimits = DEFAULT_LIMITS) -> ValidityLimits:
    """``limits`` for a run whose network is rebuilt from the grains' current positions:
    without the two grain-travel limits (see the module docstring)."""
    return replace(limits, displacement_over_domain=None, displacement_over_diameter_open=None)


def limits_for(rebuild: str, follows_grains: bool = True) -> ValidityLimits:
    """The validity limits of a run with ``[run] rebuild`` = ``rebuild`` on a backend
    whose contacts do (``follows_grains``) or do not follow the grains: the defaults
    with rebuild "off" or a backend that does not ("spring"), else
    :func:`following_limits`."""
    return following_limits() if rebuild != "off" and follows_grains else DEFAULT_LIMITS


def oscillations(inlet_pressure: ArrayLike, factor: float) -> int:
    """Longest run of consecutive see-saw steps of the inlet pressure: steps that change
    it by more than ``factor`` (up or down), each reversing the previous one."""
    p = np.asarray(inlet_pressure, dtype=float)
    p = p[np.isfinite(p) & (p > 0)]
    if p.size < 3:
        return 0
    lr = np.diff(np.log(p))
    big = np.abs(lr) > np.log(factor)
    flip = big[1:] & big[:-1] & (np.sign(lr[1:]) != np.sign(lr[:-1]))
    longest = run = 0
    for f in flip:
        run = run + 1 if f else 0
        longest = max(longest, run)
    return longest


def mechanics_reasons(
    *,
    radius: float,
    domain_size: float,
    max_overlap: float,
    max_displacement: float,
    fractured: bool,
    limits: ValidityLimits = DEFAULT_LIMITS,
) -> list[str]:
    """The grain state's share of :func:`validity_reasons`: why a pack with this
    largest overlap and displacement (m) is past what the lattice describes (empty:
    it is not).  The coupling loop checks it after every mechanics solve."""
    reasons = []
    if max_overlap > limits.overlap_over_radius * radius:
        reasons.append(
            f"contact overlap {_past(max_overlap / radius, limits.overlap_over_radius)} grain "
            "radii exceeds Hertz's range "
            f"(≤ {limits.overlap_over_radius:g} radii)"
        )
    on_domain = limits.displacement_over_domain
    if on_domain is not None and max_displacement > on_domain * domain_size:
        reasons.append(
            f"max |u| {max_displacement * 1e3:.4g} mm is {max_displacement / domain_size:.3g} "
            f"of the domain (≤ {on_domain:g} for a small-strain pack)"
        )
    d = 2.0 * radius
    open_ = limits.displacement_over_diameter_open
    if fractured and open_ is not None and max_displacement > open_ * d:
        reasons.append(
            f"a fractured pack moved a grain {_past(max_displacement / d, open_)} grain diameters "
            f"(≤ {open_:g} once contacts open)"
        )
    return reasons


def validity_reasons(
    *,
    radius: float,
    domain_size: float,
    max_overlap: float,
    max_displacement: float,
    fractured: bool,
    inlet_pressure: ArrayLike,
    arrays: Mapping[str, ArrayLike],
    unstable_at_event: int | None = None,
    unstable_detail: Mapping[str, Any] | None = None,
    limits: ValidityLimits = DEFAULT_LIMITS,
) -> list[str]:
    """Why a run's result is outside the model's validity (empty: it is within).

    radius: grain radius a, m; domain_size: the lattice's side, m; max_overlap and
    max_displacement: the run's largest contact overlap and grain displacement, m;
    inlet_pressure: per event, Pa; arrays: every field to check for NaN / inf;
    unstable_at_event: the first event at which the pack lost stability (the
    backend's tangent stiffness stopped being positive definite, or no equilibrium
    was found), None if never; unstable_detail: the backend's account of it
    (``non_positive_pivots``, ``relaxation_moved_radii``), which names which."""
    reasons = []
    bad = [name for name, a in arrays.items() if not np.all(np.isfinite(np.asarray(a)))]
    scalars = {"max_overlap": max_overlap, "max_displacement": max_displacement}
    bad += [name for name, v in scalars.items() if not np.isfinite(v)]
    if bad:
        reasons.append(f"non-finite values in {', '.join(bad)}")
    reasons += mechanics_reasons(
        radius=radius,
        domain_size=domain_size,
        max_overlap=max_overlap,
        max_displacement=max_displacement,
        fractured=fractured,
        limits=limits,
    )
    if unstable_at_event is not None:
        reasons.append(_unstable_reason(unstable_at_event, unstable_detail or {}))
    swings = oscillations(inlet_pressure, limits.oscillation_factor)
    if swings >= limits.oscillation_events:
        reasons.append(
            f"inlet pressure oscillates: {swings} consecutive swings by more than a factor "
            f"{limits.oscillation_factor:g}"
        )
    return reasons


def _past(value: float, limit: float) -> str:
    """``value`` (past ``limit``) with 3 significant digits, more where 3 would print
    the limit itself ("1.0004", not "1", past a limit of 1)."""
    for digits in range(3, 10):
        text = f"{value:.{digits}g}"
        if text != f"{limit:g}":
            return text
    return f"{value!r}"


def unstable_kind(detail: Mapping[str, Any]) -> str:
    """How a pack was judged unstable, from the backend's account of it
    (``non_positive_pivots``, ``relaxation_moved_radii``): "pivots" (a tangent not
    positive definite, or no account given) or "flowed" (a relaxation that moved a
    grain its bound of radii without settling).  A relaxation that neither settled
    nor showed either is a solver failure, raised, never a verdict."""
    if int(detail.get("non_positive_pivots") or 0) > 0 or "relaxation_moved_radii" not in detail:
        return "pivots"
    return "flowed"


def _unstable_reason(event: int, detail: Mapping[str, Any]) -> str:
    """The outside-validity line of a pack found unstable at ``event``."""
    kind = unstable_kind(detail)
    moved = float(detail.get("relaxation_moved_radii") or 0.0)
    if kind == "pivots":
        return (
            f"the pack lost stability at event {event} (tangent stiffness not positive "
            "definite): past that point a quasi-static model does not follow the grains, "
            "which rearrange"
        )
    if "flow_resolves" in detail:
        return (
            f"the pack kept flowing at event {event}: after {int(detail['flow_resolves'])} "
            "solves under the pressures the flow gave on the moved grains, a grain had gone "
            f"{moved:.3g} radii without settling (no equilibrium under the event's load)"
        )
    return (
        f"the pack lost stability at event {event} (no equilibrium: the relaxation "
        f"moved a grain {moved:.3g} radii without settling): past that point a "
        "quasi-static model does not follow the grains, which rearrange"
    )
