"""The ``hmpnm`` command line: argument parsing, progress, exit codes — nothing else.

Exit status: 0 success, 1 a run failed, 2 bad input (one line on stderr, no
traceback, nothing written), 3 a result outside the model's validity (outputs
kept, the reasons on stderr and in summary.json), 10 + k a sweep in which k
cases failed (k capped at 99), 130 / 143 interrupted, 141 output pipe closed.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from .errors import CaseError, HmpnmError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
#: a run whose result is outside the model's validity (its outputs are kept)
EXIT_INVALID = 3
EXIT_BROKEN_PIPE = 141
#: a sweep with k failed cases exits with 10 + k (k capped at 99)
EXIT_SWEEP_FAILED = 10


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and an exit status of 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise _UsageError(f"{self.prog}: {message}")


def _number(
    kind: type, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False
) -> Callable[[str], float]:
    """An argparse type: a finite ``kind`` (int or float) in the given range; its
    error reads like a case field's ("-1: allowed range is [0, 0.5]")."""
    rng = f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r}: must be {'an integer' if kind is int else 'a number'} in {rng}"
            ) from None
        below = value <= lo if lo_open else value < lo
        above = value >= hi if hi_open else value > hi
        if not math.isfinite(value) or below or above:
            raise argparse.ArgumentTypeError(f"{text}: allowed range is {rng}")
        return value

    return parse


#: The option ranges, the same as the case fields they override.
COUPLING_EVERY = _number(int, 1, 10**9)
PRESSURE_TOL = _number(float, 0, math.inf, lo_open=True, hi_open=True)
CONDUCTANCE_TOL = _number(float, 0, 0.5)
MAX_EVENTS = _number(int, 1, 10**12)
LATTICE_N = _number(int, 2, 2000)
EVENT = _number(int, 1, 10**12)
WORKERS = _number(int, 1, 1024)


def _file_target(path: Path, overwrite: bool) -> Path:
    """Refuse a file output path that cannot be written or would replace a file
    without ``--overwrite`` (one line, exit 2, nothing touched)."""
    if path.is_dir():
        raise CaseError(f"--out {path}: is a folder; name a file")
    if path.exists() and not overwrite:
        raise CaseError(f"--out {path}: exists; add --overwrite to replace it")
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise CaseError(f"--out {path}: {parent} is not a folder")
    from .io.outdir import probe

    probe(parent, f"--out {path}")
    return path


def _folder_target(path: Path, command: str, overwrite: bool = False, resume: bool = False):
    from .io.outdir import check_target

    return check_target(path, command, overwrite=overwrite, resume=resume)


def _case_list(specs: Sequence[str]) -> list:
    from .case import paper, paper_ids, resolve

    if not specs:
        return [paper(i) for i in paper_ids()]
    return [resolve(s) for s in specs]


def _cmd_cases(args: argparse.Namespace) -> int:
    from .case import paper_table
    from .physics import dimensionless as dl

    paper = paper_table()
    table = paper[
        ["gamma_mN_per_m", "mu_in_mPa_s", "Q_m3_per_s", "Estar_kPa", "sigma_eff_kPa"]
    ].copy()
    table["regime"] = [
        dl.classify_regime(a, b)
        for a, b in zip(paper["Pc_over_Pfrac"], paper["Pv_over_Pfrac"], strict=True)
    ]
    print(table.to_string())
    return EXIT_OK


def _cmd_dimensionless(args: argparse.Namespace) -> int:
    from .case import paper_table
    from .io.atomic import atomic_path
    from .physics import dimensionless as dl

    if args.out:
        _file_target(args.out, args.overwrite)
    cases = _case_list(args.cases)
    ours = dl.table(cases, stiffness_convention=args.stiffness)
    cmp = dl.compare_with_reference(ours, paper_table())
    full = ours.join(cmp.drop(columns=[*dl.PRINTED_RATIOS, "regime"]))
    if args.out:
        with atomic_path(args.out) as tmp:
            full.to_csv(tmp)
    shown = cmp.copy()
    for name in dl.PRINTED_RATIOS:
        shown[f"{name}_rel_err"] = shown[f"{name}_rel_err"].map(
            lambda e: "" if e != e else f"{100 * e:.2f}%"
        )
    import pandas as pd

    with pd.option_context("display.width", 250, "display.max_columns", 50):
        print(shown.to_string(float_format=lambda v: f"{v:.3g}"))
    worst = cmp[[f"{n}_rel_err" for n in dl.PRINTED_RATIOS]].max().max()
    if worst == worst:
        print(f"largest relative error against the paper: {100 * worst:.3f}%")
    if args.out:
        print(f"wrote {args.out}", file=sys.stderr)
    return EXIT_OK


def _cmd_regime_map(args: argparse.Namespace) -> int:
    from .case import experiments
    from .io import figures
    from .physics import dimensionless as dl

    _file_target(args.out, args.overwrite)
    cases = _case_list(args.cases)
    sims = dl.table(cases, stiffness_convention=args.stiffness)
    fig = figures.regime_map(sims, experiments())
    figures.save(fig, args.out)
    print(f"wrote {args.out}", file=sys.stderr)
    return EXIT_OK


def _progress_bar(
    args: argparse.Namespace, desc: str, unit: str, total: int | None = None, leave: bool = True
):
    """A tqdm bar on stderr (off with --quiet or when stderr is not a terminal)."""
    from tqdm import tqdm

    disable = bool(args.quiet) or not sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit=unit, disable=disable, file=sys.stderr, leave=leave)


def _cmd_run(args: argparse.Namespace) -> int:
    from .case import resolve
    from .jobs.run import run

    case = resolve(args.case)
    bar = _progress_bar(args, f"{case.case_id} events", "ev", leave=False)
    every = max(1, case.network.n**2 // 200)

    def progress(row: dict) -> None:
        if row["event"] % every == 0:
            bar.update(row["event"] - bar.n)
            bar.set_postfix(
                S=f"{row['saturation']:.2f}",
                p_in=f"{row['inlet_pressure_Pa']:.3g}Pa",
                u=f"{1e3 * row['max_displacement_m']:.3g}mm",
                refresh=False,
            )

    out = args.out or Path("runs") / case.case_id
    _folder_target(out, "run", overwrite=args.overwrite)
    try:
        result = run(
            case,
            backend=args.backend,
            flow_mode=args.flow_mode,
            coupling_every=args.coupling_every,
            coupling_pressure_tol_Pa=args.coupling_pressure_tol,
            max_events=args.max_events,
            conductance_tol=args.conductance_tol,
            fidelity=args.fidelity,
            progress=progress,
        )
        bar.update(len(result.outcome.history) - bar.n)
    finally:
        bar.close()
    paths = result.write(
        out, figures=not args.no_figures, vtk=not args.no_vtk, overwrite=args.overwrite
    )
    s = result.summary
    print(
        f"{s['case_id']} on {s['backend']} ({s['flow_mode']}): {s['events']} events, "
        f"breakthrough saturation {s['saturation_at_breakthrough']:.3f}, "
        f"P_max {s['P_max_Pa']:.4g} Pa, max |u| {1e3 * s['max_displacement_m']:.4g} mm "
        f"({'deformed' if s['deformed'] else 'not deformed'}"
        f"{', fractured' if s['fractured'] else ''}), {s['wall_time_s']['total']:.2f} s"
    )
    print(f"outputs: {Path(out).resolve()}")
    for key, path in paths.items():
        print(f"  {key:<8} {path}")
    return _validity_status(s)


def _validity_status(summary: dict) -> int:
    """EXIT_INVALID with the reasons on stderr when a result is outside the model's
    validity (its outputs are kept and say so), else EXIT_OK."""
    if summary.get("valid", True):
        return EXIT_OK
    reasons = "; ".join(summary.get("validity_reasons", [])) or "see summary.json"
    print(f"outside the model's validity: {reasons}", file=sys.stderr)
    return EXIT_INVALID


def _parse_sets(items: Sequence[str] | None) -> dict:
    """--set section.key=VALUE pairs; VALUE as TOML (numbers, true, "text") or plain text."""
    import tomllib

    out = {}
    for item in items or []:
        if "=" not in item:
            raise CaseError(f"--set {item!r}: expected section.key=VALUE")
        key, raw = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        out[key.strip()] = value
    return out


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .case import apply_keys, collect_cases
    from .jobs.sweep import SweepInterrupted, sweep

    sets = _parse_sets(args.set)
    pairs = [(apply_keys(c, sets, "--set"), p) for c, p in collect_cases(args.cases)]
    out = args.out or Path("sweep")
    bar = _progress_bar(args, "cases", "case")

    def progress(done: int, total: int, row: dict) -> None:
        bar.total = total
        bar.update(done - bar.n)
        bar.set_postfix(last=row["case_id"], status=row["status"], refresh=False)

    try:
        result = sweep(
            pairs,
            out,
            workers=args.workers,
            executor="dask" if args.scheduler else args.executor,
            scheduler=args.scheduler,
            retry_failed=args.retry_failed,
            save_runs=not args.no_save_runs,
            write_vtk=args.vtk,
            write_figures=args.figures,
            progress=progress,
            backend=args.backend,
            flow_mode=args.flow_mode,
            coupling_every=args.coupling_every,
            conductance_tol=args.conductance_tol,
            fidelity=args.fidelity,
        )
    except SweepInterrupted as stop:
        print(f"hmpnm: {stop.describe()}", file=sys.stderr)
        return 128 + stop.signum
    finally:
        bar.close()
    print(
        f"sweep: {result.ran} run, {result.skipped} already done, {result.failed} failed, "
        f"{result.invalid} outside the model's validity ({result.wall_s:.1f} s)"
    )
    for cid, err in result.failures:
        print(f"  failed {cid}: {err}")
    for cid, why in result.outside_validity:
        print(f"  outside the model's validity {cid}: {why}")
    print(f"results: {(Path(out) / 'results.csv').resolve()}")
    return EXIT_OK if result.failed == 0 else EXIT_SWEEP_FAILED + min(result.failed, 99)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .jobs.sweep import SweepInterrupted
    from .studies.reproduce import reproduce

    bar = _progress_bar(args, "paper cases", "case", total=50)

    def progress(done: int, total: int, row: dict) -> None:
        bar.total = total
        bar.update(done - bar.n)

    try:
        info = reproduce(
            args.out,
            workers=args.workers,
            n=args.n,
            progress=progress,
            conductance_tol=args.conductance_tol,
        )
    except SweepInterrupted as stop:
        print(f"hmpnm: {stop.describe()}", file=sys.stderr)
        return 128 + stop.signum
    finally:
        bar.close()
    print(
        f"reproduce: sweep {info['sweep_s']:.1f} s, total {info['total_s']:.1f} s; "
        f"{info['agree']} statements agree, {info['disagree']} disagree, "
        f"{info['not_checked']} not checked; {info['failed']} cases failed, "
        f"{info['invalid']} outside the model's validity; "
        f"max|u| ~ (P_max/E)^{info['exponent']:.2f} (R² {info['r2']:.2f})"
    )
    for cid, err in info["failures"]:
        print(f"  failed {cid}: {err}")
    print(f"report: {(Path(args.out) / 'report.md').resolve()}")
    failed = info["failed"]
    return EXIT_OK if failed == 0 else EXIT_SWEEP_FAILED + min(failed, 99)


def _cmd_render(args: argparse.Namespace) -> int:
    from .jobs.render import render

    _folder_target(args.out, "render", overwrite=args.overwrite)
    paths = render(args.case, backend=args.backend, out=args.out, event=args.event)
    print(f"rendered the {args.backend} input of {args.case}:")
    for key, path in paths.items():
        print(f"  {key:<7} {Path(path).resolve()}")
    return EXIT_OK


def _cmd_compare(args: argparse.Namespace) -> int:
    import pandas as pd

    from .case import resolve
    from .jobs.compare import compare

    case = resolve(args.case)
    if args.n:
        case = case.replace(**{"network.n": args.n})
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    if args.out:
        _folder_target(args.out, "compare", overwrite=args.overwrite)
    info = compare(
        case,
        backends,
        out=args.out,
        overwrite=args.overwrite,
        coupling_every=args.coupling_every,
        progress=(None if args.quiet else lambda b: print(f"running {b} …", file=sys.stderr)),
    )
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(info["table"].to_string(float_format=lambda v: f"{v:.4g}"))
    if args.out:
        print(f"outputs: {Path(args.out).resolve()} (compare.csv, compare.png)")
    invalid = [b for b, r in info["results"].items() if not r.summary.get("valid", True)]
    for b in invalid:
        reasons = "; ".join(info["results"][b].summary["validity_reasons"])
        print(f"outside the model's validity ({b}): {reasons}", file=sys.stderr)
    return EXIT_INVALID if invalid else EXIT_OK


def _cmd_chart(args: argparse.Namespace) -> int:
    from .studies.speed_accuracy import best_per_regime, study

    _folder_target(args.out, "chart", overwrite=args.overwrite)
    table = study(
        args.out,
        n_spring=args.n_spring,
        n_dem=args.n_dem,
        overwrite=args.overwrite,
        progress=None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True)),
    )
    print(best_per_regime(table).to_string(index=False))
    print(f"outputs: {Path(args.out).resolve()} (speed_accuracy.csv, speed_accuracy.png)")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    from ._version import __version__

    parser = _Parser(
        prog="hmpnm",
        description="Flow-driven deformation of granular porous media (HM-PNM).",
    )
    parser.add_argument("--version", action="version", version=f"hmpnm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("cases", help="list the shipped paper cases S1–S50")
    p.set_defaults(func=_cmd_cases)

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
    p.set_defaults(func=_cmd_dimensionless)

    p = sub.add_parser("regime-map", help="draw the Pc/Pfrac–Pv/Pfrac regime map as PNG")
    p.add_argument(
        "cases", nargs="*", metavar="CASE", help="case ids or TOML files; default all S1–S50"
    )
    p.add_argument("--out", type=Path, required=True, help="PNG file to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.add_argument("--stiffness", choices=["grain", "medium"], default="grain")
    p.set_defaults(func=_cmd_regime_map)

    p = sub.add_parser("run", help="run one case to breakthrough (coupled flow + mechanics)")
    p.add_argument("case", metavar="CASE", help="a shipped case id (S17) or a TOML case file")
    p.add_argument("--backend", help="mechanics backend (default: the case's, spring)")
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
        "(default: the backend's, 1 for spring, 25 for yade and liggghts)",
    )
    p.add_argument(
        "--coupling-pressure-tol",
        type=PRESSURE_TOL,
        metavar="PA",
        help="solve the mechanics when a pore pressure changed by more than PA",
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
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--no-vtk", action="store_true")
    p.set_defaults(func=_cmd_run)

    p = sub.add_parser("sweep", help="run many cases in parallel, resumably")
    p.add_argument(
        "cases",
        nargs="*",
        metavar="CASE",
        help="case ids, case files or grid specs (TOML with [grid]); default S1–S50",
    )
    p.add_argument("--out", type=Path, help="sweep folder (default ./sweep); rerun to resume")
    p.add_argument("--backend")
    p.add_argument("--workers", type=int, help="processes (default: one per core)")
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
        type=int,
        metavar="K",
        help="mechanics every K events (default: the backend's)",
    )
    p.add_argument("--conductance-tol", type=float, default=0.0, metavar="REL")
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
    p.set_defaults(func=_cmd_sweep)

    p = sub.add_parser("render", help="write a case's standalone DEM input (script + forces)")
    p.add_argument("case", metavar="CASE")
    p.add_argument("--backend", default="yade", help="DEM engine (yade; liggghts)")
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
    p.set_defaults(func=_cmd_render)

    p = sub.add_parser("compare", help="run a case on several backends and compare them")
    p.add_argument("case", metavar="CASE")
    p.add_argument("--backends", default="spring,yade", help="comma-separated (first = reference)")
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
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("chart", help="studies drawn as charts: speed-accuracy")
    p.add_argument("which", choices=["speed-accuracy"])
    p.add_argument("--out", type=Path, default=Path("speed_accuracy"))
    p.add_argument(
        "--overwrite", action="store_true", help="replace an earlier chart output in --out"
    )
    p.add_argument("--n-spring", type=LATTICE_N, default=50)
    p.add_argument("--n-dem", type=LATTICE_N, default=20)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_chart)

    p = sub.add_parser("reproduce", help="run the paper's S1–S50 study and write its report")
    p.add_argument("--out", type=Path, default=Path("reproduction"), help="report folder")
    p.add_argument("--workers", type=int)
    p.add_argument("--n", type=int, help="lattice size (default the paper's 50)")
    p.add_argument("--conductance-tol", type=float, default=0.0, metavar="REL")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_cmd_reproduce)

    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hmpnm`` command; returns the exit status."""
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        return int(args.func(args))
    except _UsageError as exc:
        print(f"{exc} (see 'hmpnm --help')", file=sys.stderr)
        return EXIT_USAGE
    except CaseError as exc:
        print(f"hmpnm: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except HmpnmError as exc:
        print(f"hmpnm: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        print("hmpnm: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of our output went away (``| head``): stop quietly.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_BROKEN_PIPE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
