"""What the sub-commands share: exit codes, option types with the case fields'
ranges, output-target checks, progress bars."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import CaseError

if TYPE_CHECKING:
    from ..case.schema import NumberField

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
#: a run whose result is outside the model's validity (its outputs are kept)
EXIT_INVALID = 3
EXIT_BROKEN_PIPE = 141
EXIT_INTERRUPTED = 130  # SIGINT (Ctrl-C)
EXIT_TERMINATED = 143  # SIGTERM
#: a sweep with k failed cases exits with 10 + k (k capped at 99)
EXIT_SWEEP_FAILED = 10


class UsageError(Exception):
    pass


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line and an exit status of 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: {message}")


class Number:
    """An argparse type: a finite int or float in a range, which ``allowed()`` gives as
    (kind, lo, hi, lo_open, hi_open) when first needed (the case schema loads only
    then); its error reads like a case field's ("-1: allowed range is [0, 0.5]")."""

    def __init__(self, allowed: Callable[[], NumberField]) -> None:
        self._allowed = allowed

    @property
    def allowed(self) -> tuple[type, float, float, bool, bool]:
        kind, rng = self._allowed()
        return (kind, *rng)

    def __call__(self, text: str) -> float:
        kind, rng = self._allowed()
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r}: must be {'an integer' if kind is int else 'a number'} in {rng}"
            ) from None
        if not math.isfinite(value) or not rng.admits(value):
            raise argparse.ArgumentTypeError(f"{text}: allowed range is {rng}")
        return value


def number(
    kind: type, lo: float, hi: float, lo_open: bool = False, hi_open: bool = False
) -> Number:
    """A :class:`Number` of an option that is no case field."""

    def allowed() -> NumberField:
        from ..case.schema import NumberField, Range

        return NumberField(kind, Range(lo, hi, lo_open, hi_open))

    return Number(allowed)


def case_field(section: str, name: str) -> Number:
    """A :class:`Number` in the range the case schema gives field ``section.name``."""

    def allowed() -> NumberField:
        from ..case.schema import number_field

        return number_field(section, name)

    return Number(allowed)


def run_option(range_name: str, kind: type) -> Number:
    """A :class:`Number` in the range the case schema gives a run option that is no
    case field (``WORKERS_RANGE``)."""

    def allowed() -> NumberField:
        from ..case import schema

        return schema.NumberField(kind, getattr(schema, range_name))

    return Number(allowed)


#: The options that override a case field take its range from the schema.
COUPLING_EVERY = case_field("run", "coupling_every")
PRESSURE_TOL = case_field("run", "coupling_pressure_tol_Pa")
MOTION_TOL = case_field("run", "coupling_motion_tol")
MAX_EVENTS = case_field("run", "max_events")
LATTICE_N = case_field("network", "n")
EVENT = case_field("run", "max_events")  # a filling event of a run: 1 to max_events' top
DEM_TOL = case_field("dem", "unbalanced_tol")  # [dem] unbalanced_tol
CONDUCTANCE_TOL = number(float, 0, 0.5)
WORKERS = run_option("WORKERS_RANGE", int)


def backend_name(text: str) -> str:
    """An argparse type: a name in the backend registry."""
    from ..registry import backend_names

    allowed = backend_names()
    if text not in allowed:
        raise argparse.ArgumentTypeError(f"{text!r}: one of {', '.join(allowed)}")
    return text


def dem_backend(text: str) -> str:
    """An argparse type: a registered backend that writes a standalone DEM input."""
    from ..jobs.render import renderable_backends

    allowed = renderable_backends()
    if text not in allowed:
        raise argparse.ArgumentTypeError(
            f"{text!r}: a backend with a DEM input, one of {', '.join(allowed)}"
        )
    return text


def backend_list(text: str) -> str:
    """An argparse type: distinct registered backend names, comma-separated (returned
    as given, without blanks)."""
    from ..registry import backend_names

    allowed = backend_names()
    names = [b.strip() for b in text.split(",")]
    bad = [b for b in names if b not in allowed]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"{text!r}: comma-separated names among {', '.join(allowed)}"
        )
    repeated = sorted({b for b in names if names.count(b) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f"{text!r}: {repeated[0]} named twice; name it once")
    return ",".join(names)


def beside_backend(text: str) -> str:
    """An argparse type: a registered backend's name, "default" or "none"."""
    from ..registry import backend_names

    allowed = backend_names()
    if text not in (*allowed, "default", "none"):
        raise argparse.ArgumentTypeError(
            f"{text!r}: one of {', '.join(allowed)}, default (contact beside spring) or none"
        )
    return text


def _seed_max() -> int:
    """The largest network seed the case schema allows."""
    from ..case.schema import number_field

    return int(number_field("network", "seed").range.hi)


def seed_list(text: str) -> list[int]:
    """An argparse type: seeds as "0-4" (a range, both ends included) or "0,3,7"."""
    top = _seed_max()
    rule = f"1 to 100 distinct seeds, each in [0, {top}] (e.g. 0-4)"
    try:
        if "-" in text.strip("-"):
            lo, hi = (int(x) for x in text.split("-", 1))
            if hi - lo >= 100:  # before the list is built (0-99999999999 is 1e11 seeds)
                raise argparse.ArgumentTypeError(f"{text}: {rule}")
            seeds = list(range(lo, hi + 1))
        else:
            seeds = [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: seeds as A-B or A,B,C") from None
    if (
        not seeds
        or len(seeds) > 100
        or min(seeds) < 0
        or max(seeds) > top
        or len(set(seeds)) != len(seeds)
    ):
        raise argparse.ArgumentTypeError(f"{text}: {rule}")
    return seeds


def lattice_sizes(text: str) -> list[int]:
    """An argparse type: distinct lattice sizes, comma-separated ("20,50"), each in
    the range the case schema gives ``network.n``."""
    sizes = []
    parts = text.split(",")
    for part in parts:
        try:
            sizes.append(int(LATTICE_N(part.strip())))
        except argparse.ArgumentTypeError as exc:
            # one size reads like the case field's refusal; in a list, the list first
            raise argparse.ArgumentTypeError(exc if len(parts) == 1 else f"{text}: {exc}") from None
    repeated = sorted({n for n in sizes if sizes.count(n) > 1})
    if repeated:
        raise argparse.ArgumentTypeError(f"{text}: {repeated[0]} named twice; name it once")
    return sizes


def file_target(path: Path, overwrite: bool) -> Path:
    """Refuse a file output that cannot be written, or would replace a file without
    ``--overwrite`` (one line, exit 2, nothing touched)."""
    from ..io.outdir import check_file_target

    return check_file_target(path, overwrite=overwrite)


def folder_target(path: Path, command: str, overwrite: bool = False, resume: bool = False):
    from ..io.outdir import check_target

    return check_target(path, command, overwrite=overwrite, resume=resume)


def held_folder(path: Path, command: str, overwrite: bool = False):
    """Hold ``path`` as ``command``'s output folder while the block runs (checked, and
    refused while another hmpnm process holds it)."""
    from ..io.outdir import holding

    return holding(path, command, overwrite=overwrite)


def case_list(specs: Sequence[str]) -> list:
    from ..case import paper, paper_ids, resolve

    if not specs:
        return [paper(i) for i in paper_ids()]
    return [resolve(s) for s in specs]


def progress_bar(
    args: argparse.Namespace, desc: str, unit: str, total: int | None = None, leave: bool = True
):
    """A tqdm bar on stderr (off with --quiet or when stderr is not a terminal)."""
    from tqdm import tqdm

    disable = bool(args.quiet) or not sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit=unit, disable=disable, file=sys.stderr, leave=leave)


def validity_status(summary: dict) -> int:
    """EXIT_INVALID with the reasons on stderr when a result is outside the model's
    validity (its outputs are kept and say so), else EXIT_OK."""
    if summary.get("valid", True):
        return EXIT_OK
    reasons = "; ".join(summary.get("validity_reasons", [])) or "see summary.json"
    stopped = summary.get("mechanics_stopped_at_event")
    if stopped is not None and stopped < summary.get("events", 0):
        tail = "the flow ran on alone"
        if str(summary.get("stop_reason") or "").startswith("the flow failed"):
            tail += " until it failed, summary.json's stop_reason says where"
        reasons += f" (the grains were held after event {stopped}; {tail})"
    print(f"outside the model's validity: {reasons}", file=sys.stderr)
    return EXIT_INVALID


def parse_sets(items: Sequence[str] | None) -> dict:
    """--set section.key=VALUE pairs; VALUE as TOML (numbers, true, "text") or plain text."""
    import tomllib

    out = {}
    for item in items or []:
        if "=" not in item:
            raise CaseError(f"--set {item!r}: expected section.key=VALUE")
        key, raw = item.split("=", 1)
        if "\n" in raw or "\r" in raw:
            raise CaseError(f"--set {item!r}: the value is one line")
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        key = key.strip()
        if key in out:
            raise CaseError(f"--set {key}: given twice ({out[key]!r} and {value!r}); give it once")
        out[key] = value
    return out
