"""The argument parser of the ``hmpnm`` command."""

from __future__ import annotations

import argparse
from pathlib import Path

from . import commands as c
from .options import (
    CONDUCTANCE_TOL,
    COUPLING_EVERY,
    DEM_TOL,
    EVENT,
    LATTICE_N,
    MAX_EVENTS,
    MOTION_TOL,
    PRESSURE_TOL,
    WORKERS,
    Parser,
    backend_list,
    backend_name,
    beside_backend,
    dem_backend,
    lattice_sizes,
    seed_list,
)


def build_parser() -> argparse.ArgumentParser:
    from .._version import __version__

    parser = Parser(
        prog="hmpnm",
        description="Flow-driven deformation of granular porous media (HM-PNM).",
    )
    parser.add_argument("--version", action="version", version=f"hmpnm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True

    p = sub.add_parser("cases", help="list the shipped paper cases S1–S50")
    p.set_defaults(func=c.cmd_cases)

    p = sub.add_parser(
        "dimensionless", help="dimensionless numbers of cases beside the paper's printed ones"
    )
    p.add_argument(
        "cases", nargs="*", metavar="CASE", help="case ids (S17) or TOML files; default all S1–S50"
    )
    p.add_argument("--out", type=Path, help="also write the full table as CSV here")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument(
        "--stiffness",
        choices=["grain", "medium"],
        default="grain",
        help="modulus convention of Pfrac (default grain: E = 2E*, as in the paper's tables)",
    )
    p.set_defaults(func=c.cmd_dimensionless)

    p = sub.add_parser("regime-map", help="draw the Pc/Pfrac–Pv/Pfrac regime map as PNG")
    p.add_argument(
        "cases", nargs="*", metavar="CASE", help="case ids or TOML files; default all S1–S50"
    )
    p.add_argument("--out", type=Path, required=True, help="PNG file to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--stiffness", choices=["grain", "medium"], default="grain")
    p.set_defaults(func=c.cmd_regime_map)

    p = sub.add_parser("run", help="run one case to breakthrough (coupled flow + mechanics)")
    p.add_argument("case", metavar="CASE", help="a shipped case id (S17) or a TOML case file")
    p.add_argument(
        "--backend",
        type=backend_name,
        help="mechanics backend (default: the case's, contact; spring is the paper's "
        "normal-only block-spring model, 35-178 %% off DEM in max |u|)",
    )
    p.add_argument("--out", type=Path, help="output folder (default runs/CASE)")
    p.add_argument(
        "--overwrite", action="store_true", help="replace an earlier run output in --out"
    )
    p.add_argument("--flow-mode", choices=["dynamic", "quasi-static"])
    p.add_argument(
        "--coupling-every",
        type=COUPLING_EVERY,
        metavar="K",
        help="solve the mechanics every K filling events "
        "(default: the backend's, 25 for contact, yade and liggghts, 1 for spring)",
    )
    p.add_argument(
        "--coupling-pressure-tol",
        type=PRESSURE_TOL,
        metavar="PA",
        help="solve the mechanics when a pore pressure changed by more than PA",
    )
    p.add_argument(
        "--coupling-motion-tol",
        type=MOTION_TOL,
        metavar="FRAC",
        help="solve the mechanics when the grains' motion since the last solve, predicted "
        "on its tangent, exceeds FRAC of the current max |u| (contact; others couple "
        "every --coupling-every events)",
    )
    p.add_argument(
        "--conductance-tol",
        type=CONDUCTANCE_TOL,
        default=0.0,
        metavar="REL",
        help="keep factorized conductances while every one is within REL (at most 0.5) "
        "of its current value (default 0: exact)",
    )
    p.add_argument("--max-events", type=MAX_EVENTS)
    p.add_argument(
        "--fidelity",
        choices=["fixed", "auto"],
        help="auto: choose the least model (flow mode, backend, coupling) for the case",
    )
    p.add_argument(
        "--pore-volumes",
        choices=["moving", "fixed"],
        help="moving (the default): each pore's volume follows its four grains; fixed: "
        "the initial volumes throughout (docs/pore_volumes.md)",
    )
    p.add_argument(
        "--seeds",
        type=seed_list,
        metavar="A-B",
        help="run the case on each of these network seeds: a sweep folder (results.csv; "
        "seeds.csv with the verdicts as k of N seeds)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--no-vtk", action="store_true")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change the case, e.g. --set network.pack=random (repeatable)",
    )
    p.set_defaults(func=c.cmd_run)

    p = sub.add_parser("sweep", help="run many cases in parallel, resumably")
    p.add_argument(
        "cases",
        nargs="*",
        metavar="CASE",
        help="case ids, case files or grid specs (TOML with [grid]); default S1–S50",
    )
    p.add_argument(
        "--seeds",
        type=seed_list,
        metavar="A-B",
        help="run every case on each of these network seeds (ids CASE-sK); seeds.csv "
        "gives the verdicts as k of N seeds and max |u| mean ± sd",
    )
    p.add_argument("--out", type=Path, help="sweep folder (default ./sweep); rerun to resume")
    p.add_argument(
        "--backend", type=backend_name, help="mechanics backend (default: each case's, contact)"
    )
    p.add_argument("--workers", type=WORKERS, help="processes (default: one per core)")
    p.add_argument("--executor", choices=["process", "serial", "dask"], default="process")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on the dask.distributed scheduler at ADDRESS (tcp://host:port)",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change every case, e.g. --set network.n=20 (repeatable)",
    )
    p.add_argument("--flow-mode", choices=["dynamic", "quasi-static"])
    p.add_argument(
        "--coupling-every",
        type=COUPLING_EVERY,
        metavar="K",
        help="mechanics every K events (default: the backend's)",
    )
    p.add_argument("--conductance-tol", type=CONDUCTANCE_TOL, default=0.0, metavar="REL")
    p.add_argument(
        "--fidelity",
        choices=["fixed", "auto"],
        help="auto: each case runs the least model that answers it",
    )
    p.add_argument("--retry-failed", action="store_true", help="run failed cases again")
    p.add_argument(
        "--no-save-runs",
        action="store_true",
        help="keep only the results table, not each case's folder",
    )
    p.add_argument("--vtk", action="store_true", help="write each case's VTK series")
    p.add_argument("--figures", action="store_true", help="write each case's figures")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=c.cmd_sweep)

    p = sub.add_parser("render", help="write a case's standalone DEM input (script + forces)")
    p.add_argument("case", metavar="CASE")
    p.add_argument(
        "--backend", type=dem_backend, default="yade", help="DEM engine (yade; liggghts)"
    )
    p.add_argument("--out", type=Path, default=Path("dem_input"))
    p.add_argument(
        "--overwrite", action="store_true", help="replace an earlier render output in --out"
    )
    p.add_argument(
        "--event",
        type=EVENT,
        help="use the fluid forces of this filling event "
        "(default: breakthrough) of the case run on the spring backend",
    )
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change the case, e.g. --set network.pack=random (repeatable)",
    )
    p.set_defaults(func=c.cmd_render)

    p = sub.add_parser("compare", help="run a case on several backends and compare them")
    p.add_argument("case", metavar="CASE")
    p.add_argument(
        "--backends",
        type=backend_list,
        default="spring,yade",
        help="distinct backends, comma-separated (first = reference)",
    )
    p.add_argument("--out", type=Path)
    p.add_argument(
        "--overwrite", action="store_true", help="replace an earlier compare output in --out"
    )
    p.add_argument("--n", type=LATTICE_N, help="lattice size for this comparison")
    p.add_argument(
        "--coupling-every",
        type=COUPLING_EVERY,
        metavar="K",
        help="exactly this interval on every backend, never refined "
        "(default: the largest backend default)",
    )
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change the case, e.g. --set network.pack=random (repeatable)",
    )
    p.set_defaults(func=c.cmd_compare)

    p = sub.add_parser("chart", help="studies drawn as charts: speed-accuracy")
    p.add_argument("which", choices=["speed-accuracy"])
    p.add_argument("--out", type=Path, default=Path("speed_accuracy"))
    p.add_argument(
        "--overwrite", action="store_true", help="replace an earlier chart output in --out"
    )
    p.add_argument(
        "--n",
        type=lattice_sizes,
        default=[20],
        help="lattice sizes, comma-separated (e.g. 20,50): every case and method at each "
        "(default 20)",
    )
    p.add_argument(
        "--reference-dem-tol",
        type=DEM_TOL,
        default=1e-5,
        help="[dem] unbalanced_tol of the reference ladder's DEM runs (default 1e-5, "
        "converged on small loads; the DEM methods keep the case's own)",
    )
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=c.cmd_chart)

    p = sub.add_parser("reproduce", help="run the paper's S1–S50 study and write its report")
    p.add_argument("--out", type=Path, default=Path("reproduction"), help="report folder")
    p.add_argument("--workers", type=WORKERS)
    p.add_argument("--n", type=LATTICE_N, help="lattice size (default the paper's 50)")
    p.add_argument(
        "--backend",
        type=backend_name,
        help="mechanics backend of the study (default spring: the paper's model)",
    )
    p.add_argument(
        "--seeds",
        type=seed_list,
        metavar="A-B",
        help="run every case on these network seeds; verdicts as k of N seeds",
    )
    p.add_argument(
        "--beside",
        type=beside_backend,
        default="default",
        metavar="BACKEND",
        help="a second backend whose verdicts the report puts beside the study's and the "
        "paper's (default: contact beside a spring study; 'none' for none)",
    )
    p.add_argument("--conductance-tol", type=CONDUCTANCE_TOL, default=0.0, metavar="REL")
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="change every case, e.g. --set network.pack=random (repeatable)",
    )
    p.set_defaults(func=c.cmd_reproduce)

    p = sub.add_parser("validate", help="hmpnm against outside references: report + CSV")
    p.add_argument("--out", type=Path, default=Path("validation"), help="report folder")
    p.add_argument(
        "--overwrite", action="store_true", help="replace an earlier validate output in --out"
    )
    p.add_argument("--quick", action="store_true", help="small sizes (seconds, not minutes)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="the pack the network rows run on, e.g. --set network.pack=random "
        "(network.pack, radius_min_fraction, radius_max_fraction, pack_seed; repeatable)",
    )
    p.set_defaults(func=c.cmd_validate)

    return parser
