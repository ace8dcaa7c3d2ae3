"""Backend "contact" against the DEM engines: agreement, stability, convergence, cost.

Runs, in this one script (MODEL.md §11, issue 13):

* dem_tolerance: LIGGGHTS and YADE at ``[dem] unbalanced_tol`` 1e-3, 1e-4, 1e-5
  (1e-6 if 1e-5 still moves) on S3 n = 20, 50 and S17 n = 20: max |u|, its change
  between successive tolerances and the mechanics time; the converged tolerance
  per engine (REFERENCE_TOL, which the agreement part uses);
* agreement: paper cases coupled every 25 events (the DEM default) on contact,
  LIGGGHTS and YADE; max |u| and the displacement-field RMSD (of the final
  fields) against each engine, and the verdicts deformed / fractured /
  rearranged (DEM) — unstable (contact);
* frictionless packs: the jittered n = 12 pack with no load (DEM rearranges,
  contact should say unstable) and the stiff n = 8 pack under 0.05·F0 (elastic);
* convergence: S17 and S16 max |u| on contact at n = 25, 50, 100 (LIGGGHTS at
  n = 25, 50 beside it: the DEM growth) and S17 over network seeds 0–4 at n = 50;
* ladder: rigid, spring, contact and the DEM engines on S17 and S3;
* cost: S17 at n = 50 on contact coupled every event and every 25 events, each
  also with the first-landed solver path (alternately, same process), then
  LIGGGHTS coupled every 25 events right after (summary mechanics wall time).

Prints a table and writes benchmarks/results/bench_contact.csv.

    python benchmarks/bench_contact.py [--parts dem_tolerance agreement frictionless
        convergence cost ladder] [--dem-tol liggghts=1e-3 yade=1e-4] [--label RUN]
        [--no-yade-50] [--append] [--cases S17 S16] [--sizes 25 50 100]
        [--dem-sizes 25 50] [--seed-cases S17] [--out docs/data/bench_contact.csv]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from _common import write_rows
from _contact_common import (
    DEFAULT_TOL,
    EVERY,
    REFERENCE_TOL,
    TOL_CASES,
    _dem_case,
    _fmt,
    _key,
    _parse,
    _print_row,
    _run,
    _verdicts,
    dem_tolerance,
)

from hmpnm import network, physics
from hmpnm.backends import get
from hmpnm.backends.base import pack_spec
from hmpnm.case import paper
from hmpnm.errors import MechanicsDidNotConverge

AGREEMENT = [
    ("S17", 20),
    ("S16", 20),
    ("S3", 20),
    ("S11", 20),
    ("S37", 20),
    ("S17", 50),
    ("S3", 50),
]
VERDICTS = [("S48", 20), ("S15", 20), ("S35", 20)]


def agreement(rows, yade_50: bool, only=None, dem_tol=None, engines=("liggghts", "yade")) -> None:
    """contact against each DEM engine, the engine relaxed to ``dem_tol[engine]``
    (``[dem] unbalanced_tol``; REFERENCE_TOL by default)."""
    dem_tol = dict(REFERENCE_TOL if dem_tol is None else dem_tol)
    for case_id, n in AGREEMENT + VERDICTS:
        if only and case_id not in only:
            continue
        case = paper(case_id).replace(**{"network.n": n})
        c = _run(case, "contact")
        dems = [e for e in engines if e == "liggghts" or n <= 20 or yade_50]
        for dem in dems:
            tol = dem_tol[dem]
            try:
                d = _run(_dem_case(case, tol), dem)
            except MechanicsDidNotConverge as e:  # a pack that flows never settles
                rows.append(
                    {"part": "agreement" if (case_id, n) in AGREEMENT else "verdicts",
                     "case": case_id, "n": n, "dem": dem, "coupling_every": EVERY,
                     "dem_verdicts": f"error: {e}"[:160], "dem_tol": tol}
                )  # fmt: skip
                _print_row(rows[-1])
                if tol >= DEFAULT_TOL:
                    continue
                tol = DEFAULT_TOL  # then the default's answer, labelled as such
                d = _run(_dem_case(case, tol), dem)
            sd, sc = d["summary"], c["summary"]
            m_d = sd["max_displacement_m"]
            rows.append(
                {
                    "part": "agreement" if (case_id, n) in AGREEMENT else "verdicts",
                    "case": case_id,
                    "n": n,
                    "dem": dem,
                    "coupling_every": EVERY,
                    "contact_max_u_mm": 1e3 * sc["max_displacement_m"],
                    "dem_max_u_mm": 1e3 * m_d,
                    "max_u_err_pct": 100 * (sc["max_displacement_m"] / m_d - 1),
                    "rmsd_pct_of_dem_max": 100 * physics.displacement_rmsd(c["u"], d["u"]) / m_d,
                    "contact_verdicts": _verdicts(sc),
                    "dem_verdicts": _verdicts(sd),
                    "contact_mech_s": c["mech"],
                    "dem_mech_s": d["mech"],
                    "contact_run_s": c["wall"],
                    "dem_run_s": d["wall"],
                    "dem_tol": tol,
                }
            )
            _print_row(rows[-1])


def inlet_load(net, spec, fraction: float):
    """Grain forces (N) of pore pressures decaying from the inlet, the largest pore
    push ``fraction``·F0 (tests/conftest.py's load)."""
    d = np.hypot(*(net.pore_coords - net.pore_coords[net.inlet]).T)
    p = fraction * spec.confining_force / (2 * spec.radius**2) * np.exp(-d / (4 * spec.radius))
    return physics.pore_forces(p, net.pore_particles, spec.radius, net.n_particles)


def frictionless(rows) -> None:
    # jittered n = 12, no load: DEM rearranges
    changes = {"grains.friction_coefficient": 0.0, "dem.jitter": 1e-4, "dem.settle_steps": 30000}
    case = paper("S17").replace(**{"network.n": 12, **changes})
    net = network.from_case(case)
    spec = pack_spec(net, case)
    zero = np.zeros((net.n_particles, 2))
    out = {}
    for name in ("contact", "liggghts", "yade"):
        with get(name)() as be:
            be.build(spec)
            be.apply_forces(zero)
            info = be.solve()
            out[name] = (be.positions() - spec.positions, info)
    ci = out["contact"][1]
    for dem in ("liggghts", "yade"):
        di = out[dem][1]
        rows.append(
            {
                "part": "frictionless",
                "case": "S17 mu=0 jitter 1e-4 a, no load",
                "n": 12,
                "dem": dem,
                "contact_verdicts": "unstable" if ci.unstable else "stable",
                "dem_verdicts": "rearranged" if di.rearranged else "elastic",
                "contact_non_positive_pivots": ci.details["non_positive_pivots"],
                "dem_contacts_gained": di.details.get("contacts_gained"),
            }
        )
        _print_row(rows[-1])
    # stiff n = 8 under 0.05·F0: stable, elastic
    case = paper("S17").replace(
        **{
            "network.n": 8,
            "grains.friction_coefficient": 0.0,
            "grains.effective_modulus_Pa": 5e7,
        }
    )
    net = network.from_case(case)
    spec = pack_spec(net, case)
    f = inlet_load(net, spec, 0.05)
    out = {}
    for name in ("contact", "liggghts", "yade"):
        with get(name)() as be:
            be.build(spec)
            be.apply_forces(f)
            info = be.solve()
            out[name] = (be.positions() - spec.positions, info)
    uc, ci = out["contact"]
    for dem in ("liggghts", "yade"):
        ud, di = out[dem]
        m_d = float(np.hypot(*ud.T).max())
        rows.append(
            {
                "part": "frictionless",
                "case": "S17 mu=0 E*=50 MPa, 0.05 F0 inlet load",
                "n": 8,
                "dem": dem,
                "contact_max_u_mm": 1e3 * float(np.hypot(*uc.T).max()),
                "dem_max_u_mm": 1e3 * m_d,
                "max_u_err_pct": 100 * (float(np.hypot(*uc.T).max()) / m_d - 1),
                "rmsd_pct_of_dem_max": 100 * physics.displacement_rmsd(uc, ud) / m_d,
                "contact_verdicts": "unstable" if ci.unstable else "stable",
                "dem_verdicts": "rearranged" if di.rearranged else "elastic",
            }
        )
        _print_row(rows[-1])


def convergence(
    rows, cases=("S17", "S16"), sizes=(25, 50, 100), dem_sizes=(25, 50), seed_cases=("S17",)
) -> None:
    """max |u| on contact at each size (and LIGGGHTS at ``dem_sizes``: the DEM growth
    to compare with), then over network seeds 0–4 at n = 50."""
    for case_id in cases:
        for n in sizes:
            case = paper(case_id).replace(**{"network.n": n})
            c = _run(case, "contact")
            s = c["summary"]
            row = {
                "part": "convergence",
                "case": case_id,
                "n": n,
                "seed": paper(case_id).network.seed,
                "coupling_every": EVERY,
                "contact_max_u_mm": 1e3 * s["max_displacement_m"],
                "P_max_Pa": s["P_max_Pa"],
                "contact_verdicts": _verdicts(s),
                "contact_mech_s": c["mech"],
                "contact_run_s": c["wall"],
                "coupling_steps": s["coupling_steps"],
                "mech_iterations": s["solver"]["mechanics_iterations"],
                "unstable_at_event": (s.get("unstable_at") or [{}])[0].get("event"),
                "unstable_load_fraction": (s.get("unstable_at") or [{}])[0].get("load_fraction"),
                "unstable_moved_radii": (s.get("unstable_at") or [{}])[0].get(
                    "relaxation_moved_radii"
                ),
                "mech_stopped_at_event": s.get("mechanics_stopped_at_event"),
                "mech_limit_steps": s.get("mechanics_limit_steps"),
            }
            if n in dem_sizes:
                try:
                    d = _run(case, "liggghts")
                except MechanicsDidNotConverge as e:  # the DEM relaxation stalled
                    row.update(dem="liggghts", dem_verdicts=f"error: {e}"[:120])
                    rows.append(row)
                    _print_row(row)
                    continue
                sd = d["summary"]
                row.update(
                    dem="liggghts",
                    dem_max_u_mm=1e3 * sd["max_displacement_m"],
                    max_u_err_pct=100 * (s["max_displacement_m"] / sd["max_displacement_m"] - 1),
                    dem_verdicts=_verdicts(sd),
                    dem_mech_s=d["mech"],
                )
            rows.append(row)
            _print_row(rows[-1])
    for case_id in seed_cases:
        for seed in range(5):
            case = paper(case_id).replace(**{"network.n": 50, "network.seed": seed})
            c = _run(case, "contact")
            s = c["summary"]
            rows.append(
                {
                    "part": "seeds",
                    "case": case_id,
                    "n": 50,
                    "seed": seed,
                    "coupling_every": EVERY,
                    "contact_max_u_mm": 1e3 * s["max_displacement_m"],
                    "contact_verdicts": _verdicts(s),
                    "contact_mech_s": c["mech"],
                    "contact_run_s": c["wall"],
                }
            )
            _print_row(rows[-1])


def ladder(rows) -> None:
    """rigid < spring < contact < DEM on the same scenes, every 25 events."""
    for case_id, n in (("S17", 20), ("S17", 50), ("S3", 50)):
        case = paper(case_id).replace(**{"network.n": n})
        names = ["rigid", "spring", "contact", "liggghts"] + (["yade"] if n <= 20 else [])
        for name in names:
            r = _run(case, name)
            s = r["summary"]
            rows.append(
                {
                    "part": "ladder",
                    "case": case_id,
                    "n": n,
                    "dem": name,
                    "coupling_every": EVERY,
                    "max_u_mm": 1e3 * s["max_displacement_m"],
                    "P_max_Pa": s["P_max_Pa"],
                    "saturation": s["saturation_at_breakthrough"],
                    "verdicts": _verdicts(s),
                    "mech_s": r["mech"],
                }
            )
            _print_row(rows[-1])


def cost(rows) -> None:
    """S17 n = 50: contact every event and every 25 events, with the first-landed
    solver path (hmpnm.testing.CONTACT_PREVIOUS) and SuperLU in place of CHOLMOD
    (CONTACT_SUPERLU) run alternately in this process; then LIGGGHTS every 25 events
    right after contact's every-25 run."""
    from hmpnm.backends import _cholmod
    from hmpnm.testing import CONTACT_PREVIOUS, CONTACT_SUPERLU

    case = paper("S17").replace(**{"network.n": 50})
    paths = [("contact previous", CONTACT_PREVIOUS), ("contact superlu", CONTACT_SUPERLU)]
    if _cholmod.available():
        paths.append(("contact", {"factorization": "cholmod"}))
    else:
        print("scikit-sparse is not installed: 'contact' is the SuperLU path")
        paths.append(("contact", CONTACT_SUPERLU))
    runs = []
    for every in (1, EVERY):
        for label, options in paths:
            runs.append((label, every, _run(case, "contact", every=every, options=options)))
    c25 = runs[-1][2]
    l25 = _run(case, "liggghts")
    runs.append(("liggghts", EVERY, l25))
    for label, every, r in runs:
        s = r["summary"]
        rows.append(
            {
                "part": "cost",
                "case": "S17",
                "n": 50,
                "dem": label,
                "coupling_every": every,
                "coupling_steps": s["coupling_steps"],
                "max_u_mm": 1e3 * s["max_displacement_m"],
                "run_total_s": s["wall_time_s"]["total"],
                "flow_s": s["wall_time_s"]["flow"],
                "mech_s": s["wall_time_s"]["mechanics"],
                "mech_iterations": s["solver"]["mechanics_iterations"],
                **({"dem_tol": DEFAULT_TOL} if label == "liggghts" else {}),
            }
        )
        _print_row(rows[-1])
    for every in (1, EVERY):
        by = {label: r for label, e, r in runs if e == every and label != "liggghts"}
        for label in ("contact previous", "contact superlu"):
            rows.append(
                {
                    "part": "cost",
                    "case": "S17",
                    "n": 50,
                    "dem": f"{label} / contact",
                    "coupling_every": every,
                    "mech_ratio": by[label]["mech"] / by["contact"]["mech"],
                    "total_ratio": by[label]["summary"]["wall_time_s"]["total"]
                    / by["contact"]["summary"]["wall_time_s"]["total"],
                }
            )
            _print_row(rows[-1])
    rows.append(
        {
            "part": "cost",
            "case": "S17",
            "n": 50,
            "dem": "liggghts / contact",
            "coupling_every": EVERY,
            "mech_ratio": l25["mech"] / c25["mech"],
        }
    )
    _print_row(rows[-1])


def table(rows) -> str:
    """The markdown table docs/backends.md carries."""
    cols = [
        "part",
        "case",
        "n",
        "dem",
        "contact_max_u_mm",
        "dem_max_u_mm",
        "max_u_err_pct",
        "rmsd_pct_of_dem_max",
        "contact_verdicts",
        "dem_verdicts",
        "contact_mech_s",
        "dem_mech_s",
    ]
    lines = ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    for r in rows:
        if r["part"] in ("agreement", "verdicts", "frictionless"):
            lines.append("| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |")
    other = [r for r in rows if r["part"] not in ("agreement", "verdicts", "frictionless")]
    if other:
        keys = []
        for r in other:
            keys += [k for k in r if k not in keys]
        lines += ["", "| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
        for r in other:
            lines.append("| " + " | ".join(_fmt(r.get(c, "")) for c in keys) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--parts",
        nargs="+",
        default=["agreement", "frictionless", "convergence", "cost", "ladder"],
        choices=["dem_tolerance", "agreement", "frictionless", "convergence", "cost", "ladder"],
    )
    parser.add_argument(
        "--no-yade-50", action="store_true", help="skip YADE at n = 50 (~45 s per run)"
    )
    parser.add_argument("--cases", nargs="+", default=["S17", "S16"], help="convergence cases")
    parser.add_argument("--agreement-cases", nargs="*", help="agreement: only these cases")
    parser.add_argument("--agreement-engines", nargs="+", default=["liggghts", "yade"])
    parser.add_argument("--sizes", type=int, nargs="+", default=[25, 50, 100])
    parser.add_argument(
        "--dem-sizes", type=int, nargs="*", default=[25, 50], help="convergence: LIGGGHTS too"
    )
    parser.add_argument("--seed-cases", nargs="*", default=["S17"], help="convergence: seeds 0-4")
    parser.add_argument(
        "--dem-tol",
        nargs="+",
        default=[f"{k}={v:g}" for k, v in REFERENCE_TOL.items()],
        help="agreement: [dem] unbalanced_tol per engine, e.g. liggghts=1e-3 yade=1e-4",
    )
    parser.add_argument(
        "--tol-cases",
        nargs="+",
        default=[f"{c}:{n}" for c, n in TOL_CASES],
        help="dem_tolerance: CASE:n items",
    )
    parser.add_argument("--tol-engines", nargs="+", default=["liggghts", "yade"])
    parser.add_argument("--label", default="", help="the 'run' column of this run's rows")
    parser.add_argument(
        "--append",
        action="store_true",
        help="keep the rows already in --out; a new row replaces an old one of the same "
        "part, case, n, engine, DEM tolerance and seed",
    )
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_contact.csv"
    )
    args = parser.parse_args(argv)
    for name in ("liggghts", "yade"):
        cls = get(name)
        if not cls.available():
            print(f"{name} is not installed here: {cls.unavailable_reason()}", file=sys.stderr)
            return 2
    dem_tol = {k: float(v) for k, v in (item.split("=") for item in args.dem_tol)}
    old: list[dict] = []
    if args.append and args.out.exists():
        import csv

        with open(args.out, newline="") as fh:
            old = [{k: _parse(v) for k, v in r.items() if v != ""} for r in csv.DictReader(fh)]
        for r in old:  # rows from before the dem_tol column ran at the default
            if r.get("dem") in ("liggghts", "yade") and "dem_tol" not in r:
                r["dem_tol"] = DEFAULT_TOL
    rows: list[dict] = []
    t0 = time.perf_counter()

    def _save() -> Path:
        for r in rows:
            if args.label:
                r.setdefault("run", args.label)
        keys = {_key(r) for r in rows}
        return write_rows([r for r in old if _key(r) not in keys] + rows, args.out)

    for part in args.parts:
        if part == "dem_tolerance":
            tol_cases = [(c, int(n)) for c, n in (x.split(":") for x in args.tol_cases)]
            dem_tolerance(rows, tol_cases, args.tol_engines)
        elif part == "agreement":
            agreement(
                rows, not args.no_yade_50, args.agreement_cases, dem_tol, args.agreement_engines
            )
        elif part == "frictionless":
            frictionless(rows)
        elif part == "convergence":
            convergence(rows, args.cases, args.sizes, args.dem_sizes, args.seed_cases)
        elif part == "ladder":
            ladder(rows)
        else:
            cost(rows)
        _save()  # after every part: a stopped run keeps what ran
    print()
    print(table(rows))
    print(f"\n{len(rows)} rows in {time.perf_counter() - t0:.0f} s -> {_save()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
