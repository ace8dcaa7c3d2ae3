"""scripts/bad_inputs.py: its enumeration reaches every case field and every option,
its verdicts are the stated ones, and a deterministic subset of its tries FAILs none.

The subset (the whole takes about 9 minutes, most of it chart / reproduce / validate
runs on in-range --out names): every option of every sub-command with every bad
value, but of the values inside an option's range only the first (they are names or
numbers that take the same path), none on those three study commands; and every field of
the case schema under its SI name, in a case file and through --set, with every bad
value (the other units of a field go through the same conversion, tried in the full
run whose table is docs/data/bad_inputs.csv)."""

from __future__ import annotations

import csv
import dataclasses
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = ROOT / "scripts" / "bad_inputs.py"  # (and its bad_inputs_sandbox.py)


@pytest.fixture(scope="module")
def bad():
    spec = importlib.util.spec_from_file_location("bad_inputs", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bad_inputs"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def trials(bad):
    return bad.all_trials()


def test_every_case_field_is_tried_with_every_value_by_both_routes(bad, trials):
    from hmpnm.case.schema import SECTIONS, Case

    labels = {label for label, _ in bad.VALUES}
    assert {"nan", "+inf", "-inf", "zero", "negative", "huge 1e300", "huge 10**30"} <= labels
    assert {"string", "list", "table"} <= labels
    tried: dict[tuple[str, str], set[str]] = {}
    for t in trials:
        tried.setdefault((t.route, t.name), set()).add(t.label)
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            assert tried[("case file", f"[{section}] {f.name}")] == labels, f.name
            assert tried[("--set", f"{section}.{f.name}")] == labels, f.name
        assert ("case file", f"[{section}] bogus_key") in tried
        assert ("--set", f"{section}.bogus_key") in tried
    for f in dataclasses.fields(Case):
        if f.name not in SECTIONS:
            key = "id" if f.name == "case_id" else f.name
            assert tried[("case file", key)] == labels


def test_every_option_of_every_command_is_tried(bad, trials):
    import argparse

    from hmpnm.cli import build_parser

    labels = {label for label, _ in bad.VALUES}
    tried: dict[tuple[str, str], set[str]] = {}
    for t in trials:
        if t.route == "option":
            tried.setdefault((t.command, t.name), set()).add(t.label)
    parser = build_parser()
    commands = {"(top)": parser, **bad._subparsers(parser)}
    assert {"run", "sweep", "render", "compare", "reproduce", "validate", "chart"} <= set(commands)
    for command, sub in commands.items():
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction | argparse._SubParsersAction):
                continue
            assert tried[(command, bad._key(action))] == labels, (command, action.dest)
        assert (command, "--bogus-option") in tried


def test_the_verdicts_are_the_stated_ones(bad):
    import bad_inputs_sandbox as sandbox  # beside the script, on the path it set

    t = bad.Trial("option", "run", "--max-events", "zero", "0", [], False, ("--max-events",))
    line = "hmpnm run: argument --max-events: 0: allowed range is [1, 1e+12]"
    assert sandbox.classify(t, 2, line + "\n", []).outcome == "refused"
    assert sandbox.classify(t, 2, line + "\nmore\n", []).outcome == "FAIL"  # two lines
    assert sandbox.classify(t, 2, line, ["work/out"]).outcome == "FAIL"  # wrote something
    assert sandbox.classify(t, 2, "hmpnm: error: no", []).outcome == "FAIL"  # names nothing
    assert sandbox.classify(t, 1, "Traceback (most recent call last):\n", []).outcome == "FAIL"
    assert sandbox.classify(t, 0, "", ["work/out"]).outcome == "FAIL"  # out of range, accepted
    ok = dataclasses.replace(t, in_range=True)
    assert sandbox.classify(ok, 0, "", ["work/out", "work/out/summary.json"]).outcome == "accepted"
    assert sandbox.classify(ok, 3, "outside validity", ["work/out"]).outcome == "accepted"
    assert sandbox.classify(ok, 0, "", ["work/elsewhere"]).outcome == "FAIL"
    assert sandbox.classify(ok, 0, "", ["tmp/left-behind"]).outcome == "FAIL"
    assert sandbox.classify(ok, 2, line, []).outcome == "FAIL"  # refused a value in range
    assert sandbox.classify(ok, 11, "", ["work/out"]).outcome == "FAIL"  # a failed sweep row


def test_the_declared_ranges_decide_in_range(bad):
    from hmpnm.case.schema import Grains, NetworkSpec

    fields = {f.name: f for f in dataclasses.fields(NetworkSpec)}
    assert bad.field_accepts(fields["seed"], 0)
    assert not bad.field_accepts(fields["seed"], 10**30)
    assert not bad.field_accepts(fields["n"], 4.0)  # an integer field
    assert not bad.field_accepts(fields["disorder"], True)
    (radius,) = (f for f in dataclasses.fields(Grains) if f.name == "radius_m")
    assert not bad.field_accepts(radius, float("nan"))


def _subset(trials, heavy):
    from hmpnm.case.schema import SECTIONS

    si = {f"{s}.{f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls)} | {
        f"[{s}] {f.name}" for s, cls in SECTIONS.items() for f in dataclasses.fields(cls)
    }
    out, in_range_run = [], set()
    for t in trials:
        if t.route == "option":
            if t.in_range:  # one in-range value per option, none on the study commands
                if t.command in heavy or (t.command, t.name) in in_range_run:
                    continue
                in_range_run.add((t.command, t.name))
            out.append(t)
        elif t.name in si or "bogus" in t.name or not t.name.startswith(("[", *SECTIONS)):
            out.append(t)
    return out


def test_a_deterministic_subset_fails_none(bad, trials):
    subset = _subset(trials, bad.HEAVY)
    assert len(subset) > 900
    results = [(t, bad.run_trial(t)) for t in subset]
    fails = [
        f"{t.route} {t.command} {t.name}={t.value}: {o.line}"
        for t, o in results
        if o.outcome == "FAIL"
    ]
    assert fails == []
    refused = sum(o.outcome == "refused" for _, o in results)
    accepted = sum(o.outcome == "accepted" for _, o in results)
    assert refused + accepted == len(subset) and accepted > 20


def test_the_committed_table_is_a_full_run_of_the_current_enumeration(bad, trials):
    """docs/data/bad_inputs.csv holds one row per try of the enumeration, in order, none
    skipped; every bad value refused, and no FAIL (LIGGGHTS's Open MPI session folder
    in $TMPDIR was the last, before its worker got a TMPDIR of its own)."""
    with open(bad.OUT_CSV, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["route"], r["command"], r["field_or_option"], r["value"]) for r in rows] == [
        (t.route, t.command, t.name, t.value) for t in trials
    ]
    assert {r["outcome"] for r in rows} <= {"refused", "accepted", "FAIL"}
    assert [r for r in rows if r["outcome"] == "FAIL"] == []
    by_trial = {(t.route, t.command, t.name, t.value): t for t in trials}
    for r in rows:
        t = by_trial[(r["route"], r["command"], r["field_or_option"], r["value"])]
        if t.in_range is False:
            assert r["outcome"] == "refused" and r["exit_code"] == "2", r
