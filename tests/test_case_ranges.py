"""The case fields' ranges are written once, in the schema's field metadata: the
options that override a field and the network's own check refuse exactly where the
case refuses, with the same range in the message."""

from __future__ import annotations

import argparse
import math

import pytest

from hmpnm.case import paper
from hmpnm.case.schema import Range, number_field
from hmpnm.errors import CaseError


def test_a_range_reads_as_its_interval_and_admits_its_ends_unless_open():
    assert str(Range(0, 0.5)) == "[0, 0.5]"
    assert str(Range(1, 10**12)) == "[1, 1e+12]"
    assert str(Range(0, math.inf, lo_open=True, hi_open=True)) == "(0, inf)"
    assert str(Range(0, math.pi / 2, hi_open=True)) == "[0, 1.5708)"
    closed, open_ = Range(1, 2), Range(1, 2, lo_open=True, hi_open=True)
    assert closed.admits(1) and closed.admits(2) and not closed.admits(2.0000001)
    assert not open_.admits(1) and not open_.admits(2) and open_.admits(1.5)


def _option(command: str, flag: str) -> argparse.Action:
    from hmpnm.cli import build_parser

    parser = build_parser()
    (sub,) = (a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    (action,) = (a for a in sub.choices[command]._actions if flag in a.option_strings)
    return action


#: (command, option, the case field it overrides)
OVERRIDES = [
    ("run", "--coupling-every", "run", "coupling_every"),
    ("sweep", "--coupling-every", "run", "coupling_every"),
    ("compare", "--coupling-every", "run", "coupling_every"),
    ("run", "--coupling-pressure-tol", "run", "coupling_pressure_tol_Pa"),
    ("run", "--max-events", "run", "max_events"),
    ("compare", "--n", "network", "n"),
    ("chart", "--n", "network", "n"),
    ("reproduce", "--n", "network", "n"),
    ("chart", "--reference-dem-tol", "dem", "unbalanced_tol"),
]


@pytest.mark.parametrize(("command", "flag", "section", "name"), OVERRIDES)
def test_an_option_refuses_where_its_case_field_refuses(command, flag, section, name):
    kind, rng = number_field(section, name)
    parse = _option(command, flag).type
    ends = [v for v in (rng.lo, rng.hi) if math.isfinite(v)]
    step = 1 if kind is int else 1e-9 * max(1.0, abs(rng.hi) if math.isfinite(rng.hi) else 1.0)
    outside = [rng.lo - step, *([rng.hi + step] if math.isfinite(rng.hi) else [])]
    base = paper("S17")
    for value in [*ends, *outside]:
        value = kind(value)
        try:
            base.replace(**{f"{section}.{name}": value})
            case_refuses = ""
        except CaseError as exc:
            case_refuses = str(exc)
        try:
            parse(str(value))
            option_refuses = ""
        except argparse.ArgumentTypeError as exc:
            option_refuses = str(exc)
        assert bool(option_refuses) == bool(case_refuses), (flag, value)
        if case_refuses and "allowed range" in case_refuses:
            assert option_refuses == f"{value}: allowed range is {rng}"
            assert f"allowed range is {rng}" in case_refuses


def test_the_lattice_refuses_the_n_the_case_refuses():
    from hmpnm.network import lattice

    lo = number_field("network", "n").range.lo
    with pytest.raises(CaseError) as exc:
        lattice(lo - 1)
    assert str(exc.value) == f"n = {lo - 1}: allowed range is [2, 2000]"
    with pytest.raises(CaseError, match=r"allowed range is \[2, 2000\]"):
        paper("S17").replace(**{"network.n": lo - 1})
