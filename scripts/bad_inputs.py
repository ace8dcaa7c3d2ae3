"""Every field of the case schema and every option of every sub-command, tried with
NaN, ±inf, 0, a negative number, huge numbers (1e300, 10**30), the wrong type (a
string, a list, a table) and an unknown key or option, through the real command line.

The fields are read from the case dataclasses (hmpnm.case.SECTIONS) and the
options from the argparse parser (hmpnm.cli.build_parser), so a new field or
option is tried without editing this script.  Each try runs ``hmpnm`` in a fresh
sandbox folder (its own working directory, TMPDIR and --out) and is classified:

* refused   exit 2, exactly one stderr line naming the field or option, and the
            sandbox (target, working directory, TMPDIR) unchanged;
* accepted  the value is inside the range the schema or the option declares, the
            command ended in exit 0 or 3 and changed nothing outside its target;
* skipped   (only with --heavy-once) an in-range value of a study command (chart,
            reproduce, validate) that another in-range value of the same option ran;
* FAIL      anything else: a traceback, exit 1, several lines, a file left behind,
            a value outside the range accepted or one inside it refused.

Prints the table and writes docs/data/bad_inputs.csv.  ``--subprocess`` runs each
try in a new ``python -m hmpnm`` (slower); by default they run in this process
through hmpnm.cli.main with file descriptors 1 and 2 captured (children included).
Exit status: 0 if no try FAILed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import re
import sys
import time
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bad_inputs_sandbox import Outcome, run_in_process, run_subprocess, run_trial  # noqa: E402

OUT_CSV = ROOT / "docs" / "data" / "bad_inputs.csv"

#: (label, TOML literal / command-line text) of every bad value tried.
VALUES: list[tuple[str, str]] = [
    ("nan", "nan"),
    ("+inf", "inf"),
    ("-inf", "-inf"),
    ("zero", "0"),
    ("negative", "-1"),
    ("huge 1e300", "1e300"),
    ("huge 10**30", str(10**30)),
    ("string", '"abc"'),
    ("list", "[1, 2]"),
    ("table", "{a = 1}"),
    ("bool", "true"),
    ("empty", '""'),
]
UNKNOWN = ("unknown", "bogus")
#: The commands that run a whole study: their in-range values are the slow tries.
HEAVY = ("chart", "reproduce", "validate")
BASE_CASE = "S17"
#: A tiny run: the smallest lattice and a few filling events.
TINY_N = 2
TINY_EVENTS = 3


@dataclasses.dataclass
class Trial:
    """One try: ``argv`` (with ``{T}`` for the target path) run in a sandbox."""

    route: str  # "case file", "--set", "option"
    command: str
    name: str  # the field or option as a user writes it
    label: str  # which bad value
    value: str  # its text
    argv: list[str]
    in_range: bool | None  # None: the option declares no range
    needles: tuple[str, ...]  # one of these must be in a refusal's line
    target: str = "out"  # path (relative to the sandbox) the command may write
    files: dict[str, str] = dataclasses.field(default_factory=dict)  # sandbox files


# ----------------------------------------------------------------------- values


def toml_value(literal: str) -> Any:
    return tomllib.loads(f"v = {literal}")["v"]


def cli_text(literal: str) -> str:
    """The command-line text of a value: a TOML string without its quotes."""
    return literal[1:-1] if literal.startswith('"') else literal


def number_in_range(value: Any, lo: float, hi: float, lo_open: bool, hi_open: bool) -> bool:
    below = value <= lo if lo_open else value < lo
    above = value >= hi if hi_open else value > hi
    return not (below or above)


def field_accepts(f: dataclasses.Field, value: Any) -> bool:
    """Whether the schema's declaration of ``f`` (its metadata) admits ``value``."""
    meta = f.metadata
    if "range" in meta:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if meta.get("int") and not isinstance(value, int):
            return False
        if isinstance(value, float) and math.isnan(value):
            return False
        return number_in_range(value, *meta["range"])
    if "choices" in meta:
        choices = meta["choices"]
        return value in (choices() if callable(choices) else choices)
    if meta.get("str"):
        if not isinstance(value, str):
            return False
        return "pattern" not in meta or bool(meta["pattern"].fullmatch(value))
    raise ValueError(f"{f.name}: the schema declares no range, choices or type")


def _cross_field_ok(section: str, name: str, value: Any) -> bool:
    """Rules between fields of the tiny base case (S17, quarter domain, rebuild off)."""
    return not (section == "run" and name == "rebuild_strain")  # needs rebuild on


# ----------------------------------------------------------------- enumeration


def _tiny_case_toml() -> str:
    from hmpnm.case import case_to_toml, paper

    case = paper(BASE_CASE).replace(
        **{"network.n": TINY_N, "run.max_events": TINY_EVENTS, "case_id": "bad"}
    )
    return case_to_toml(case)


def _with_key(text: str, section: str | None, key: str, literal: str) -> str:
    """The case file ``text`` with ``key = literal`` in [section] (None: the top),
    replacing the line that gives the same field (in any unit) if there is one."""
    lines = text.splitlines()
    if section is None:
        start, end = 0, lines.index("[fluids]")
    else:
        start = lines.index(f"[{section}]") + 1
        end = next((i for i in range(start, len(lines)) if lines[i].startswith("[")), len(lines))
    line = f"{key} = {literal}"
    for i in range(start, end):
        if lines[i].split(" = ")[0] in _same_quantity(section, key):
            lines[i] = line
            break
    else:
        lines.insert(start if section else 1, line)
    return "\n".join(lines) + "\n"


def _same_quantity(section: str | None, key: str) -> set[str]:
    """Every key (any unit) that gives the same field as ``key``."""
    from hmpnm.case.schema import SECTIONS
    from hmpnm.case.units import UNIT_ALTERNATIVES, si_suffix

    if section is None:
        return {"id", "case_id"} if key in ("id", "case_id") else {key}
    for f in dataclasses.fields(SECTIONS[section]):
        si = si_suffix(f.name)
        if si is None:
            if f.name == key:
                return {key}
            continue
        base = f.name[: -len(si) - 1]
        keys = {f"{base}_{u}" for u in UNIT_ALTERNATIVES[si]}
        if key in keys:
            return keys
    return {key}


def _unit_keys(f: dataclasses.Field) -> list[tuple[str, float]]:
    """(key, factor to SI) of every unit a case file may give field ``f`` in."""
    from hmpnm.case.units import UNIT_ALTERNATIVES, si_suffix

    si = si_suffix(f.name)
    if si is None:
        return [(f.name, 1.0)]
    base = f.name[: -len(si) - 1]
    return [(f"{base}_{u}", factor) for u, factor in UNIT_ALTERNATIVES[si].items()]


def _run_tail() -> list[str]:
    return ["--out", "{T}", "--quiet", "--no-figures", "--no-vtk"]


def field_trials() -> Iterator[Trial]:
    """Every field of every section (in every unit), and the top-level fields, in a
    case file and (sections only) through ``run --set``; and an unknown key in each."""
    from hmpnm.case.schema import SECTIONS, Case

    text = _tiny_case_toml()
    tiny_sets = {"network.n": str(TINY_N), "run.max_events": str(TINY_EVENTS)}
    top = [f for f in dataclasses.fields(Case) if f.name not in SECTIONS]
    for f in top:
        for label, literal in VALUES:
            value = toml_value(literal)
            key = "id" if f.name == "case_id" else f.name
            yield Trial(
                "case file", "run", key, label, literal,
                ["run", "bad.toml", *_run_tail()], field_accepts(f, value),
                (f"{key} = ", f"{f.name} = ", f"Case.{f.name}"),
                files={"bad.toml": _with_key(text, None, key, literal)},
            )  # fmt: skip
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            for key, factor in _unit_keys(f):
                for label, literal in VALUES:
                    value = toml_value(literal)
                    si_value = value * factor if _is_number(value) and factor != 1 else value
                    ok = field_accepts(f, si_value) and _cross_field_ok(section, f.name, value)
                    needles = (f"{key} = ", f"{section}.{key}", f"{cls.__name__}.{f.name} ")
                    yield Trial(
                        "case file", "run", f"[{section}] {key}", label, literal,
                        ["run", "bad.toml", *_run_tail()], ok, needles,
                        files={"bad.toml": _with_key(text, section, key, literal)},
                    )  # fmt: skip
                    same = {f"{section}.{k}" for k in _same_quantity(section, key)}
                    sets = {k: v for k, v in tiny_sets.items() if k not in same}
                    sets[f"{section}.{key}"] = literal
                    yield Trial(
                        "--set", "run", f"{section}.{key}", label, literal,
                        ["run", BASE_CASE, *_set_args(sets), *_run_tail()], ok, needles,
                    )  # fmt: skip
        bogus = f"{UNKNOWN[1]}_key"
        yield Trial(
            "case file", "run", f"[{section}] {bogus}", UNKNOWN[0], "1",
            ["run", "bad.toml", *_run_tail()], False, (bogus,),
            files={"bad.toml": _with_key(text, section, bogus, "1")},
        )  # fmt: skip
        yield Trial(
            "--set", "run", f"{section}.{bogus}", UNKNOWN[0], "1",
            ["run", BASE_CASE, *_set_args({**tiny_sets, f"{section}.{bogus}": "1"}),
             *_run_tail()], False, (f"{section}.{bogus}",),
        )  # fmt: skip
    for where, key in (("case file", "bogus_key"), ("--set", "bogus.key"), ("--set", "bogus")):
        files = {"bad.toml": _with_key(text, None, key, "1")} if where == "case file" else {}
        case = "bad.toml" if files else BASE_CASE
        sets = {} if files else {**tiny_sets, key: "1"}
        yield Trial(
            where, "run", key, UNKNOWN[0], "1",
            ["run", case, *_set_args(sets), *_run_tail()], False, (key,), files=files,
        )  # fmt: skip


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _set_args(sets: dict[str, str]) -> list[str]:
    return [f"--set={k}={v}" for k, v in sets.items()]


#: The base arguments of each sub-command that make its run tiny: option -> its words
#: (a positional under its dest).  Dropped when that option is the one tried.
def _bases() -> dict[str, dict[str, list[str]]]:
    n, ev = str(TINY_N), str(TINY_EVENTS)
    tiny_set = [f"--set=network.n={n}", f"--set=run.max_events={ev}"]
    return {
        "": {"command": ["cases"]},
        "cases": {},
        "dimensionless": {"--out": ["--out", "{T}"]},
        "regime-map": {"--out": ["--out", "{T}"]},
        "run": {
            "case": [BASE_CASE], "--set": [f"--set=network.n={n}"],
            "--max-events": ["--max-events", ev], "--out": ["--out", "{T}"],
            "--quiet": ["--quiet"], "--no-figures": ["--no-figures"], "--no-vtk": ["--no-vtk"],
        },
        "sweep": {
            "cases": [BASE_CASE], "--set": tiny_set, "--executor": ["--executor", "serial"],
            "--out": ["--out", "{T}"], "--quiet": ["--quiet"], "--no-save-runs": ["--no-save-runs"],
        },
        "render": {
            "case": [BASE_CASE], "--set": [f"--set=network.n={n}"], "--out": ["--out", "{T}"],
        },
        "compare": {
            "case": [BASE_CASE], "--backends": ["--backends", "spring,rigid"], "--n": ["--n", n],
            "--set": [f"--set=run.max_events={ev}"], "--out": ["--out", "{T}"],
            "--quiet": ["--quiet"],
        },
        "chart": {"which": ["speed-accuracy"], "--n": ["--n", n], "--out": ["--out", "{T}"],
                  "--quiet": ["--quiet"]},
        "reproduce": {
            "--n": ["--n", n], "--workers": ["--workers", "1"], "--beside": ["--beside", "none"],
            "--set": [f"--set=run.max_events={ev}"], "--out": ["--out", "{T}"],
            "--quiet": ["--quiet"],
        },
        "validate": {"--quick": ["--quick"], "--out": ["--out", "{T}"], "--quiet": ["--quiet"]},
    }  # fmt: skip


_TARGET_NAMES = {"dimensionless": "out.csv", "regime-map": "out.png"}


def _key(action: argparse.Action) -> str:
    return max(action.option_strings, key=len) if action.option_strings else action.dest


def option_accepts(action: argparse.Action, text: str) -> bool | None:
    """Whether the option's declaration (its choices or type) admits ``text``; None
    when it declares nothing to check against."""
    from hmpnm.cli import options
    from hmpnm.registry import backend_names

    if action.nargs == 0:
        return False  # a flag takes no value
    if action.choices is not None:
        return text in action.choices
    kind = action.type
    if kind is not None and hasattr(kind, "allowed"):
        num, lo, hi, lo_open, hi_open = kind.allowed
        try:
            value = num(text)
        except ValueError:
            return False
        return math.isfinite(value) and number_in_range(value, lo, hi, lo_open, hi_open)
    if kind is options.seed_list:
        m = re.fullmatch(r"(\d+)-(\d+)|\d+(,\d+)*", text)
        if not m:
            return False
        if m.group(1):
            seeds = list(range(int(m.group(1)), int(m.group(2)) + 1))
        else:
            seeds = [int(x) for x in text.split(",")]
        return 1 <= len(seeds) <= 100 and len(set(seeds)) == len(seeds) and max(seeds) < 2**63
    if kind is options.beside_backend:
        return text in (*backend_names(), "default", "none")
    if kind is options.backend_name:
        return text in backend_names()
    if kind is options.dem_backend:
        from hmpnm.jobs.render import renderable_backends

        return text in renderable_backends()
    if kind is options.backend_list:
        names = [b.strip() for b in text.split(",")]
        return all(b in backend_names() for b in names) and len(set(names)) == len(names)
    if kind is Path:
        return text not in ("", ".", "..")
    if kind is None and action.dest == "scheduler":
        return bool(re.fullmatch(r"[a-z]+://[^:/\s]+:\d{1,5}", text))
    if kind is None and action.dest in ("case", "cases"):
        from hmpnm.case import paper_ids

        return text.strip().upper() in paper_ids() or (bool(text) and Path(text).is_file())
    if kind is None and action.dest == "set":
        return False  # every value tried lacks "KEY=VALUE"
    return None


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def option_trials() -> Iterator[Trial]:
    """Every option and positional of every sub-command (and the top level) with every
    bad value, and an unknown option on each."""
    from hmpnm.cli import build_parser

    parser = build_parser()
    bases = _bases()
    commands = {"": parser, **_subparsers(parser)}
    for command, sub in commands.items():
        if command not in bases:
            raise SystemExit(f"bad_inputs: no tiny base arguments for 'hmpnm {command}'")
        base = bases[command]
        target = _TARGET_NAMES.get(command, "out")
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
                continue
            key = _key(action)
            for label, literal in VALUES:
                text = cli_text(literal)
                rest = [w for k, words in base.items() if k != key for w in words]
                if action.option_strings:
                    words = [f"{key}={text}"]
                    argv = [command, *rest, *words] if command else [*words, *rest]
                    needles = (key, f"{action.dest} =")
                else:  # a positional: after "--" so "-1" is not read as an option
                    argv = [command, *rest, "--", text]
                    needles = (repr(text), action.dest)
                tgt = text if action.type is Path and key == "--out" else target
                yield Trial(
                    "option", command or "(top)", key, label, text, argv,
                    option_accepts(action, text), needles, target=tgt,
                )  # fmt: skip
        bogus = f"--{UNKNOWN[1]}-option"
        rest = [w for words in base.values() for w in words]
        argv = [command, *rest, f"{bogus}=1"] if command else [f"{bogus}=1", *rest]
        yield Trial("option", command or "(top)", bogus, UNKNOWN[0], "1", argv, False, (bogus,),
                    target=target)  # fmt: skip


def all_trials() -> list[Trial]:
    return [*field_trials(), *option_trials()]


# ------------------------------------------------------------------------ main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--subprocess", action="store_true", help="a new process per try")
    ap.add_argument("--only", help="only the tries whose name or command contains this")
    ap.add_argument(
        "--heavy-once",
        action="store_true",
        help="run one in-range value per option of chart/reproduce/validate, skip the rest",
    )
    ap.add_argument("--csv", type=Path, default=OUT_CSV, help=f"default {OUT_CSV}")
    args = ap.parse_args(argv)
    runner = run_subprocess if args.subprocess else run_in_process
    trials = all_trials()
    if args.only:
        trials = [t for t in trials if args.only in t.name or args.only == t.command]
    rows, ran_heavy = [], set()
    t0 = time.perf_counter()
    for t in trials:
        if args.heavy_once and t.command in HEAVY and t.in_range:
            if (t.command, t.name) in ran_heavy:
                rows.append((t, Outcome("", "skipped", "in range; one value of it was run")))
                continue
            ran_heavy.add((t.command, t.name))
        o = run_trial(t, runner)
        rows.append((t, o))
        print(f"{t.route:<9} {t.command:<13} {t.name:<38} {t.label:<11} {o.code!s:>4} "
              f"{o.outcome:<8} {o.line[:120]}", flush=True)  # fmt: skip
    args.csv.parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["route", "command", "field_or_option", "value", "exit_code", "outcome",
                    "stderr_line"])  # fmt: skip
        for t, o in rows:
            w.writerow([t.route, t.command, t.name, t.value, o.code, o.outcome, o.line])
    counts = {k: sum(o.outcome == k for _, o in rows) for k in ("refused", "accepted", "skipped")}
    fails = [(t, o) for t, o in rows if o.outcome == "FAIL"]
    print(
        f"\n{len(rows)} tries in {time.perf_counter() - t0:.0f} s: {counts['refused']} refused, "
        f"{counts['accepted']} accepted (in range), {counts['skipped']} skipped, "
        f"{len(fails)} FAIL; table: {args.csv}"
    )
    for t, o in fails:
        print(f"FAIL {t.route} {t.command} {t.name} = {t.value}: {o.line}")
    return 1 if fails else 0


if __name__ == "__main__":
    sys.exit(main())
