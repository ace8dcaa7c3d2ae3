"""``fidelity="auto"``: the least model that answers "does it deform, and how much".

The mechanics climb the ladder rigid < spring < contact < DEM by *measured*
error.  ``data/model_errors.csv`` (``hmpnm chart speed-accuracy`` writes it,
docs/speed_accuracy.md) holds, for every chart case and every configuration
of a rung (backend × coupling), its max |u| error and deformed verdict against
a DEM reference converged in its coupling interval, the backend's own model
error (its every-event run's), and whether the run flagged itself (contact
``unstable`` or not converging, or a run whose mechanics stopped past the
model's validity).  A case is put in a load regime
(:func:`load_regime`, from its pressure ratios); the rung chosen is the lowest
with a configuration whose every measured case in that regime kept the
verdict with its own and its model's max |u| error within ``max_u_error``, or
flagged itself (the run then climbs); of those configurations the one with
the least measured wall time.  A regime with no measured case is judged on
every measured case.  No rung qualifying means DEM (LIGGGHTS, else YADE) at
the finest coupling interval the regime's references needed.  The table holds
rows at several lattice sizes (its ``n`` column): a run is judged on the rows
measured at the size nearest its own (:func:`at_size`; the larger of two equally
near), and its reason says which, and that it is extrapolated when its size lies
outside the measured ones.

At run time (jobs/run.py): a rigid run is checked by one spring solve under
every pore's largest pressure (no grain may move more than
``rigid_check_fraction`` of the deformation threshold) and climbs otherwise;
a contact run that turns ``unstable`` or does not converge (a limit point:
the DEM pack rearranges there) is run again on DEM, and a spring or contact
run whose mechanics stopped past the model's validity (coupling.py: e.g. a
grain of a fractured pack left its neighbours) climbs to the next rung.  Flow: invasion
percolation below ``ca_quasi_static``, the dynamic engine otherwise.  The
choice, its reason, the thresholds and the measured rows it used go into
summary.json under "fidelity".
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..backends import get as get_backend
from ..backends.base import pack_spec
from ..case import Case
from ..case.resources import data_path
from ..network import Network
from ..physics import dimensionless as dl

#: The ladder below DEM, cheapest first.
RUNGS = ("rigid", "spring", "contact")
#: DEM engines, preferred first (LIGGGHTS ~7x faster per step than YADE, within 1 % on S17).
DEM_ENGINES = ("liggghts", "yade")
#: The measured table the rule reads (package data).
MODEL_ERRORS = "model_errors.csv"


@dataclass(frozen=True, kw_only=True)
class AutoThresholds:
    """The thresholds of the automatic choice."""

    ca_quasi_static: float = 1e-6
    max_u_error: float = 0.10
    """Largest measured relative max |u| error against the DEM reference a rung may have."""
    rigid_check_fraction: float = 0.1
    pressure_tol_factor: float = 3.0
    conductance_tol: float = 1e-2
    dem_every: int = 25
    none_fraction: float = 0.05
    """Both pressure ratios below this fraction of their bounds: load regime "none"."""
    dominance: float = 0.1
    """One ratio (over its bound) below this fraction of the other: that other dominates."""
    capillary_bound: float = dl.CAPILLARY_BOUND
    drag_bound: float = dl.DRAG_BOUND


DEFAULT = AutoThresholds()


def load_regime(case: Case, t: AutoThresholds = DEFAULT) -> str:
    """ "none", "capillary", "drag" or "mixed", from Pc/Pfrac and Pv/Pfrac over their
    regime bounds (x and y): none when both are below ``none_fraction``, capillary
    (drag) when y < ``dominance`` · x (x < ``dominance`` · y), mixed otherwise."""
    n = dl.numbers(case)
    x = float(n["Pc_over_Pfrac"]) / t.capillary_bound
    y = float(n["Pv_over_Pfrac"]) / t.drag_bound
    if max(x, y) < t.none_fraction:
        return "none"
    if y < t.dominance * x:
        return "capillary"
    if x < t.dominance * y:
        return "drag"
    return "mixed"


@cache
def _read_table(path: Path) -> tuple[dict[str, str], ...]:
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: the measured table of fidelity auto is missing "
            "(hmpnm chart speed-accuracy writes it as model_errors.csv)"
        )
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if "n" not in (reader.fieldnames or ()):
            raise ValueError(
                f"{path}: no 'n' column (the lattice size each row was measured at); "
                "write the table with hmpnm chart speed-accuracy"
            )
        return tuple(reader)


def _num(text: str, missing: float = float("inf")) -> float:
    return float(text) if text not in ("", "nan", "NaN") else missing


def model_errors(path: Path | None = None) -> list[dict[str, Any]]:
    """The measured rows of ``path`` (default the shipped data/model_errors.csv; a
    table without an ``n`` column is refused), one per lattice size, case and
    configuration: case, n (the lattice size measured at), load_regime, rung (its
    backend), method, coupling_every, pressure_tol_pc (× 4γ/a, or None),
    conductance_tol, err_max_u (relative, vs the DEM reference), model_err_max_u
    (the backend's every-event run's), same_deformed, flagged (the run said it left
    its model: unstable, did not converge, or its mechanics stopped past the model's
    validity), wall_s, reference_interval (the reference's coupling interval),
    reference_converged (False: the reference changed more than the chart's
    tolerance from the next coarser interval, or its ladder stopped short) and
    failed (the exception the measurement raised, "" if none)."""
    out = []
    for r in _read_table(data_path(MODEL_ERRORS) if path is None else Path(path)):
        ptol = _num(r["pressure_tol_pc"], float("nan"))
        out.append(
            {
                "case": r["case"],
                "n": int(float(r["n"])),
                "load_regime": r["load_regime"],
                "rung": r["rung"],
                "method": r["method"],
                "coupling_every": int(float(r["coupling_every"])),
                "pressure_tol_pc": None if ptol != ptol else ptol,
                "conductance_tol": _num(r["conductance_tol"], 0.0),
                "err_max_u": _num(r["err_max_u"]),
                "model_err_max_u": _num(r["model_err_max_u"]),
                "same_deformed": r["same_deformed"] == "True",
                "flagged": r["flagged"] == "True",
                "wall_s": _num(r["wall_s"]),
                "reference_interval": int(float(r["reference_interval"])),
                "reference_converged": r.get("reference_converged", "True") == "True",
                "failed": r.get("failed") or "",
            }
        )
    return out


class Sized(NamedTuple):
    """The measured rows at one lattice size (:func:`at_size`)."""

    rows: list[dict[str, Any]]
    """The rows measured at ``n``."""
    n: int
    """The measured size nearest the run's."""
    note: str
    """Which size the run is judged on, and whether that is extrapolated."""


def at_size(n: int, table: Sequence[dict[str, Any]]) -> Sized:
    """The rows of ``table`` measured at the lattice size nearest ``n`` (the larger
    of two equally near), that size, and a phrase saying so ("judged on the n = 50
    measurements"; "…; extrapolated: measured at n ≤ 50, applied at n = 100" when ``n``
    lies outside the measured sizes).  A row without its size is refused."""
    if any("n" not in r for r in table):
        raise ValueError(
            "fidelity auto's measured table has rows without 'n' (the lattice size "
            "each was measured at): write it with hmpnm chart speed-accuracy"
        )
    sizes = sorted({int(r["n"]) for r in table})
    if not sizes:
        return Sized([], n, "no measurements")
    size = min(sizes, key=lambda s: (abs(s - n), -s))
    note = f"judged on the n = {size} measurements"
    if n > sizes[-1]:
        note += f"; extrapolated: measured at n ≤ {sizes[-1]}, applied at n = {n}"
    elif n < sizes[0]:
        note += f"; extrapolated: measured at n ≥ {sizes[0]}, applied at n = {n}"
    elif n != size:
        note += f", the measured size nearest n = {n}"
    return Sized([r for r in table if int(r["n"]) == size], size, note)


def left_out(r: dict[str, Any]) -> str | None:
    """Why a measured row is no evidence for or against a rung (None: it is): its
    DEM reference did not converge, so its error is against an unknown answer."""
    if not r.get("reference_converged", True):
        return f"{r['case']} left out: its DEM reference is not converged"
    return None


def _judged(regime: str, table: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows a regime is judged on: its own with a converged reference, or, with
    none, every such row."""
    usable = [r for r in table if left_out(r) is None]
    return [r for r in usable if r["load_regime"] == regime] or usable


def _row_ok(r: dict[str, Any], t: AutoThresholds) -> bool:
    """A measured run kept the verdict with its own and its model's max |u| error
    within ``max_u_error`` — or said it left its model (the run then climbs).  A
    measurement that raised is no answer: it never supports its configuration."""
    if r.get("failed"):
        return False
    return r["flagged"] or (
        r["same_deformed"]
        and r["err_max_u"] <= t.max_u_error
        and r["model_err_max_u"] <= t.max_u_error
    )


class Rung(NamedTuple):
    """A rung chosen from the measured table (:func:`measured_rung`)."""

    rung: str
    """The rung's name, or "dem"."""
    config: dict[str, Any] | None
    """Its configuration row (None for "dem")."""
    rows: list[dict[str, Any]]
    """The measured rows judged."""


def measured_rung(
    regime: str,
    table: Sequence[dict[str, Any]],
    t: AutoThresholds = DEFAULT,
    above: str | None = None,
) -> Rung:
    """The lowest rung (above ``above`` if given) with a configuration whose every
    measured run in ``regime`` (every regime's if it has none; rows with an
    unconverged reference left out, :func:`left_out`) is within the error
    (:func:`_row_ok`, at least one not flagged); of those, the least measured wall
    time.  Returns the :class:`Rung` (its name or "dem", its configuration row, the rows judged)."""
    rows = _judged(regime, table)
    start = RUNGS.index(above) + 1 if above else 0
    for rung in RUNGS[start:]:
        configs: dict[str, list[dict[str, Any]]] = {}
        for r in rows:
            if r["rung"] == rung:
                configs.setdefault(r["method"], []).append(r)
        good = [
            rs
            for rs in configs.values()
            if all(_row_ok(r, t) for r in rs) and not all(r["flagged"] for r in rs)
        ]
        if good:
            best = min(good, key=lambda rs: sum(r["wall_s"] for r in rs))
            return Rung(rung, best[0], best)
    return Rung("dem", None, [r for r in rows if r["rung"] == RUNGS[-1]])


def dem_interval(regime: str, table: Sequence[dict[str, Any]], t: AutoThresholds = DEFAULT) -> int:
    """DEM's coupling interval (events): the finest interval at which the measured
    references of ``regime`` (all rows if it has none) converged; ``dem_every``
    without measurements."""
    rows = _judged(regime, table)
    return min((int(r["reference_interval"]) for r in rows), default=t.dem_every)


def dem_engine() -> str | None:
    """The DEM engine auto uses: the first of :data:`DEM_ENGINES` installed, or None."""
    for name in DEM_ENGINES:
        if get_backend(name).available():
            return name
    return None


def missing_dem() -> str:
    """Why no DEM engine runs here: each engine's reason, in one line."""
    return (
        "no DEM engine is installed ("
        + "; ".join(f"{name}: {get_backend(name).unavailable_reason()}" for name in DEM_ENGINES)
        + ")"
    )


def rung_changes(
    case: Case,
    rung: str,
    config: dict[str, Any] | None = None,
    t: AutoThresholds = DEFAULT,
    dem_every: int | None = None,
) -> dict[str, Any]:
    """The [run] settings of a rung in its measured configuration (coupling every
    ``coupling_every`` events, or when a pore pressure moved by more than
    ``pressure_tol_pc`` × 4γ/a, Pa); without one, spring and contact solved past
    ``pressure_tol_factor`` × 4γ/a; DEM every ``dem_every`` events."""
    if rung == "dem":
        engine = dem_engine()
        if engine is None:  # nothing above contact installed: stay on contact
            return rung_changes(case, RUNGS[-1], None, t)
        return {
            "run.backend": engine,
            "run.coupling_every": dem_every or t.dem_every,
            "run.coupling_pressure_tol_Pa": None,
        }
    every = int(config["coupling_every"]) if config else 1
    if rung == "rigid":
        return {"run.backend": "rigid", "run.coupling_every": every}
    ptol = config["pressure_tol_pc"] if config else t.pressure_tol_factor
    pc = dl.capillary_pressure(case.fluids.interfacial_tension_N_per_m, case.grains.radius_m)
    return {
        "run.backend": rung,
        "run.coupling_every": every,
        "run.coupling_pressure_tol_Pa": None if ptol is None else ptol * pc,
    }


def spring_changes(case: Case, t: AutoThresholds = DEFAULT) -> dict[str, Any]:
    """The run settings of spring solved past ``pressure_tol_factor`` × 4γ/a."""
    return rung_changes(case, "spring", None, t)


def conductance_tol(rung: str, config: dict[str, Any] | None, t: AutoThresholds = DEFAULT) -> float:
    """The conductance tolerance of a rung's run (0 for rigid and DEM)."""
    if rung not in ("spring", "contact"):
        return 0.0
    return float(config["conductance_tol"]) if config else t.conductance_tol


def _describe(rung: str, changes: dict[str, Any], tol: float) -> str:
    if rung == "rigid":
        return "rigid grains (checked afterwards by one spring solve)"
    every = changes["run.coupling_every"]
    if changes["run.backend"] in DEM_ENGINES:
        return (
            f"DEM ({changes['run.backend']}) coupled every {every} events "
            "(the finest interval its measured references in the regime needed)"
        )
    ptol = changes.get("run.coupling_pressure_tol_Pa")
    when = f"when a pore pressure moved by > {ptol:.3g} Pa" if ptol else f"every {every} events"
    return f"{changes['run.backend']} backend solved {when}, conductance tolerance {tol:g}"


def _evidence(rows: Iterable[dict[str, Any]]) -> str:
    parts = []
    for r in rows:
        if r["flagged"]:
            what = "flagged itself"
        else:
            what = f"{100 * r['err_max_u']:.3g} % (model {100 * r['model_err_max_u']:.3g} %)"
            if not r["same_deformed"]:
                what += ", verdict differs"
        parts.append(f"{r['case']} {what}")
    return ", ".join(parts) or "no measured case"


class Choice(NamedTuple):
    """What fidelity "auto" runs (:func:`choose`)."""

    case: Case
    """The case to run."""
    record: dict[str, Any]
    """The record of the choice (summary.json's ``fidelity``)."""
    conductance_tol: float
    """The conductance tolerance to run it with."""


def choose(
    case: Case,
    t: AutoThresholds = DEFAULT,
    table: Sequence[dict[str, Any]] | None = None,
) -> Choice:
    """The case to run under fidelity "auto", the record of the choice, and the
    conductance tolerance to run it with (``table``: measured rows, default the
    shipped data/model_errors.csv)."""
    n = dl.numbers(case)
    ca = float(n["Ca"])
    changes: dict[str, Any] = {}
    reasons = []
    if ca < t.ca_quasi_static:
        changes["run.flow_mode"] = "quasi-static"
        reasons.append(f"Ca = {ca:.3g} < {t.ca_quasi_static:g}: quasi-static invasion percolation")
    else:
        changes["run.flow_mode"] = "dynamic"
        reasons.append(f"Ca = {ca:.3g} ≥ {t.ca_quasi_static:g}: dynamic drainage")
    regime = load_regime(case, t)
    config: dict[str, Any] | None = None
    measured_n: int | None = None
    if case.run.backend in DEM_ENGINES:
        rung, used = "dem", []
        changes["run.backend"] = case.run.backend
        reasons.append(f"backend {case.run.backend} asked for by the case: kept")
        tol = 0.0
    else:
        sized = at_size(case.network.n, model_errors() if table is None else table)
        table = sized.rows
        rung, config, used = measured_rung(regime, table, t)
        ignored = [why for r in table if r["load_regime"] == regime and (why := left_out(r))]
        evidence = _evidence(used) + "".join(f"; {why}" for why in dict.fromkeys(ignored))
        measured = f"{rung} ({config['method']}: {evidence})" if config else ""
        measured = measured or f"DEM, none below it ({evidence})"
        if rung == "dem" and dem_engine() is None:
            rung = RUNGS[-1]  # the top rung installed here runs in DEM's place
            measured += f"; {missing_dem()}, so {rung} ran in its place"
        changes.update(rung_changes(case, rung, config, t, dem_interval(regime, table, t)))
        tol = conductance_tol(rung, config, t)
        measured_n = sized.n
        reasons.append(
            f"load regime {regime} (Pc/Pfrac = {float(n['Pc_over_Pfrac']):.3g}, "
            f"Pv/Pfrac = {float(n['Pv_over_Pfrac']):.3g}): the lowest rung within "
            f"{100 * t.max_u_error:g} % of the DEM reference in max |u| on the measured "
            f"cases ({sized.note}) is {measured}: " + _describe(rung, changes, tol)
        )
    changes["run.fidelity"] = "fixed"
    record = {
        "mode": "auto",
        "rung": rung,
        "load_regime": regime,
        "measured_n": measured_n,
        "backend": changes["run.backend"],
        "flow_mode": changes["run.flow_mode"],
        "coupling_every": changes.get("run.coupling_every"),
        "coupling_pressure_tol_Pa": changes.get("run.coupling_pressure_tol_Pa"),
        "conductance_tol": tol,
        "reason": "; ".join(reasons),
        "measured": [dict(r) for r in used],
        "thresholds": t.__dict__.copy(),
    }
    return Choice(case.replace(**changes), record, tol)


def rigid_check(network: Network, case: Case, pressures: Iterable[np.ndarray]) -> float:
    """The largest grain displacement (m) of a one-way spring solve (contact off the
    square lattice) under each of the pore-pressure fields (Pa) of a rigid run: the
    check of a rigid choice."""
    spec = pack_spec(network, case)
    fmat = network.force_map
    u_est = 0.0
    with get_backend("spring" if spec.is_lattice else "contact")() as be:
        be.build(spec)
        for p in pressures:
            be.apply_forces((fmat @ p).reshape(2, -1).T)
            be.solve()
            u_est = max(u_est, float(np.hypot(*(be.positions() - spec.positions).T).max()))
    return u_est
