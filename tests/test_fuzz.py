"""Hypothesis-driven bad input: any generated case file, --set value or CLI option
ends in exit 0, 2 or 3, never a traceback, and a refusal is one stderr line."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hmpnm.case import case_to_toml, paper
from hmpnm.cli import main

# HMPNM_FUZZ_EXAMPLES=500 HMPNM_FUZZ_RANDOM=1 explores further than the suite does.
FUZZ = settings(
    max_examples=int(os.environ.get("HMPNM_FUZZ_EXAMPLES", "40")),
    deadline=None,
    derandomize=not os.environ.get("HMPNM_FUZZ_RANDOM"),  # the suite: same examples each run
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

# Numbers around and past every field's bounds, in any unit a case file accepts.
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(10**20), max_value=10**20),
    st.sampled_from([0, -1, 1e-300, 1e-100, 1e-12, 0.5, 1, 89.9, 90, 1e6, 1e13, 1e300]),
)
values = st.one_of(numbers, st.booleans(), st.text(max_size=12))
# Each key with a plausible range (log-uniform between the two, where both are > 0):
# in-range values reach the numerics, the wild ones the validation.
KEYS = {
    ("fluids", "interfacial_tension_mN_per_m"): (1e-3, 1e4),
    ("fluids", "invading_viscosity_mPa_s"): (1e-3, 1e6),
    ("fluids", "defending_viscosity_mPa_s"): (1e-3, 1e6),
    ("fluids", "contact_angle_deg"): (0.0, 89.9),
    ("injection", "rate_m3_per_s"): (1e-12, 1e-2),
    ("grains", "radius_mm"): (1e-3, 1e3),
    ("grains", "effective_modulus_kPa"): (1e-3, 1e10),
    ("grains", "confining_stress_kPa"): (1e-3, 1e7),
    ("grains", "poisson_ratio"): (0.0, 0.49),
    ("grains", "friction_coefficient"): (0.0, 10.0),
    ("network", "n"): (2, 8),
    ("network", "disorder"): (0.0, 0.99),
    ("network", "seed"): (0, 2**40),
    ("network", "domain"): ("quarter", "full"),
    ("run", "backend"): ("rigid", "spring"),
    ("run", "flow_mode"): ("dynamic", "quasi-static"),
    ("run", "coupling_every"): (1, 50),
    ("run", "max_events"): (1, 50),
    ("run", "fidelity"): ("fixed", "auto"),
    ("dem", "timestep_safety"): (0.01, 10.0),
}


def _plausible(key: tuple[str, str]):
    lo, hi = KEYS[key]
    if isinstance(lo, str):
        return st.sampled_from([lo, hi])
    if isinstance(lo, int) and isinstance(hi, int):
        return st.integers(lo, hi)
    if lo > 0:
        return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)
    return st.floats(lo, hi)


edit = st.sampled_from(sorted(KEYS)).flatmap(
    lambda k: st.tuples(st.just(k), st.one_of(_plausible(k), _plausible(k), values))
)


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _small_case_text() -> str:
    # A small, fast case: n = 4, few events.
    case = paper("S17").replace(**{"network.n": 4, "run.max_events": 30, "case_id": "fz"})
    return case_to_toml(case)


def _set_key(text: str, section: str, key: str, value) -> str:
    lines = text.splitlines()
    head = lines.index(f"[{section}]")
    body = [i for i in range(head + 1, len(lines)) if lines[i].startswith(f"{key} =")]
    line = f"{key} = {_toml(value)}"
    if body:
        lines[body[0]] = line
    else:
        lines.insert(head + 1, line)
    return "\n".join(lines) + "\n"


def _check(code: int, err: str) -> None:
    assert code in (0, 2, 3), (code, err[-2000:])
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err


@FUZZ
@given(edits=st.lists(edit, min_size=1, max_size=4))
def test_fuzz_case_files_end_in_0_2_or_3(capsys, edits):
    text = _small_case_text()
    for (section, key), value in edits:
        text = _set_key(text, section, key, value)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fz.toml"
        path.write_text(text)
        code = main(["run", str(path), "--out", str(Path(d) / "out"), "--quiet", "--no-vtk"])
        _check(code, capsys.readouterr().err)


@FUZZ
@given(
    key=st.sampled_from([f"{s}.{k}" for s, k in sorted(KEYS)] + ["grains.colour", "x"]),
    value=values,
)
def test_fuzz_set_values_end_in_0_2_or_3(capsys, key, value):
    raw = _toml(value) if not isinstance(value, str) else value
    with tempfile.TemporaryDirectory() as d:
        argv = ["sweep", "S17", "--out", str(Path(d) / "s"), "--executor", "serial"]
        argv += ["--set", "network.n=4", "--set", "run.max_events=30", "--set", f"{key}={raw}"]
        code = main([*argv, "--quiet", "--no-save-runs"])
        err = capsys.readouterr().err
    assert code in (0, 2, 3, 11), (code, err[-2000:])  # 11: the one case failed (a row)
    assert "Traceback" not in err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err


OPTIONS = {
    "--coupling-every": st.integers(-5, 10**10).map(str),
    "--coupling-pressure-tol": numbers.map(str),
    "--conductance-tol": numbers.map(str),
    "--max-events": st.integers(-5, 10**13).map(str),
    "--backend": st.sampled_from(["rigid", "spring", "abaqus", "", "Spring", "../x"]),
    "--flow-mode": st.sampled_from(["dynamic", "quasi-static", "turbulent"]),
    "--fidelity": st.sampled_from(["fixed", "auto", "best"]),
}


@FUZZ
@given(
    opts=st.dictionaries(
        st.sampled_from(sorted(OPTIONS)), st.just(None), min_size=1, max_size=3
    ).flatmap(lambda d: st.fixed_dictionaries({k: OPTIONS[k] for k in d}))
)
def test_fuzz_run_options_end_in_0_2_or_3(capsys, opts):
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "fz.toml"
        path.write_text(_small_case_text())
        argv = ["run", str(path), "--out", str(Path(d) / "out"), "--quiet", "--no-vtk"]
        for k, v in opts.items():
            argv += [f"{k}={v}"]
        code = main(argv)
        _check(code, capsys.readouterr().err)


def test_fuzz_checks_can_fail(capsys):
    # Guard for the checks above: a refused input is exit 2 with one line.
    code = main(["run", "S17", "--conductance-tol", "-1"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    with pytest.raises(AssertionError):
        _check(1, "boom")
