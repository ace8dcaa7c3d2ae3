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
    ("run", "--coupling-motion-tol", "run", "coupling_motion_tol"),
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


def test_the_coupling_policy_refuses_the_interval_and_tolerance_the_case_refuses():
    from hmpnm.coupling import CouplingPolicy

    every = number_field("run", "coupling_every").range
    with pytest.raises(CaseError) as exc:
        CouplingPolicy(every=int(every.lo) - 1)
    assert str(exc.value) == "coupling every = 0: allowed range is [1, 1e+09]"
    CouplingPolicy(every=int(every.hi))  # the top end is allowed
    with pytest.raises(CaseError) as exc:
        CouplingPolicy(pressure_tol=0.0)
    assert str(exc.value) == "coupling pressure_tol = 0.0: allowed range is (0, inf) Pa"


@pytest.mark.parametrize("workers", [0, 1025])
def test_a_sweep_and_the_workers_option_refuse_the_same_workers(tmp_path, workers):
    from hmpnm.jobs.sweep import sweep

    with pytest.raises(CaseError) as exc:
        sweep([paper("S17")], tmp_path / "out", workers=workers)
    assert str(exc.value) == f"workers = {workers}: allowed range is [1, 1024]"
    with pytest.raises(argparse.ArgumentTypeError) as opt:
        _option("sweep", "--workers").type(str(workers))
    assert str(opt.value) == f"{workers}: allowed range is [1, 1024]"
    assert not (tmp_path / "out").exists()


def test_a_scheduler_port_outside_its_range_is_refused_naming_it():
    from hmpnm.jobs.sweep import check_scheduler_address

    assert check_scheduler_address("tcp://127.0.0.1:65535") == "tcp://127.0.0.1:65535"
    with pytest.raises(CaseError) as exc:
        check_scheduler_address("tcp://127.0.0.1:65536")
    assert str(exc.value) == (
        "--scheduler 'tcp://127.0.0.1:65536': port 65536: allowed range is [1, 65535]"
    )
