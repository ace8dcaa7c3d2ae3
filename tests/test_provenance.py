"""Provenance: summary.json's ``input_hash`` covers every input that changes a result
(the case, its [run] overrides, the run options beside it) and nothing else; the
summary records each of them.  Same hash, same result."""

from __future__ import annotations

import inspect
import json

import pytest

import hmpnm
from hmpnm.case import paper
from hmpnm.jobs import provenance
from hmpnm.jobs.rows import row_hash
from hmpnm.jobs.run import RUN_OVERRIDES, run


def _case():
    return paper("S17").replace(**{"network.n": 6, "run.backend": "spring"})


@pytest.fixture(scope="module")
def base():
    return hmpnm.run(_case()).summary


#: one change of every run() keyword that changes a result: where the summary says it
#: (a [run] setting in "inputs", a run option in "run_options") and its value there
RESULT_CHANGES = {
    "backend": ("rigid", ("inputs", "run", "backend"), "rigid"),
    "flow_mode": ("quasi-static", ("inputs", "run", "flow_mode"), "quasi-static"),
    "coupling_every": (2, ("inputs", "run", "coupling_every"), 2),
    "coupling_pressure_tol_Pa": (50.0, ("inputs", "run", "coupling_pressure_tol_Pa"), 50.0),
    "coupling_motion_tol": (0.1, ("inputs", "run", "coupling_motion_tol"), 0.1),
    "max_events": (5, ("inputs", "run", "max_events"), 5),
    "pore_volumes": ("fixed", ("inputs", "run", "pore_volumes"), "fixed"),
    # an auto run's "inputs" are the case it chose; the request is under "fidelity"
    "fidelity": ("auto", ("fidelity", "requested_run", "fidelity"), "auto"),
    "conductance_tol": (0.01, ("run_options", "conductance_tol"), 0.01),
    "refine_coupling": (False, ("run_options", "refine_coupling"), False),
    "backend_options": ({"tol": 1e-8}, ("run_options", "backend_options", "tol"), 1e-8),
    "save_every": (3, ("run_options", "save_every"), 3.0),
}


def _at(summary: dict, path: tuple[str, ...]):
    """The value at ``path`` (None where the summary has no such key)."""
    for key in path:
        summary = summary.get(key) if isinstance(summary, dict) else None
    return summary


def test_every_run_keyword_is_hashed_or_excluded_with_a_reason():
    params = inspect.signature(run).parameters
    keywords = set(params) - {"case"}
    assert set(RESULT_CHANGES) == set(RUN_OVERRIDES) | set(provenance.RESULT_OPTIONS)
    assert keywords == set(RESULT_CHANGES) | set(provenance.EXCLUDED_OPTIONS)
    # the defaults the hash fills in are run()'s own
    for key, default in provenance.RESULT_DEFAULTS.items():
        assert params[key].default == default, key


def test_the_summary_hash_is_the_sweep_rows(base):
    assert base["input_hash"] == row_hash(_case(), {})
    assert base["case_hash"] == _case().input_hash()
    assert base["run_options"] == {
        "backend_options": {},
        "conductance_tol": 0.0,
        "refine_coupling": True,
        "save_every": None,
    }


@pytest.mark.parametrize("option", list(RESULT_CHANGES))
def test_each_result_changing_option_changes_the_hash_and_is_recorded(base, option):
    value, where, recorded = RESULT_CHANGES[option]
    s = hmpnm.run(_case(), **{option: value}).summary
    assert s["input_hash"] != base["input_hash"]
    assert _at(s, where) == recorded
    assert _at(base, where) != recorded


def test_watching_and_output_options_leave_the_hash(base, tmp_path):
    seen = []
    s = hmpnm.run(
        _case(),
        out=tmp_path / "run",
        overwrite=True,
        progress=seen.append,
        track_peak_pressure=True,
        ready=lambda: None,
        # the defaults, spelt out
        conductance_tol=0,
        backend_options={},
        refine_coupling=True,
    ).summary
    assert seen  # the callback did watch
    assert s["input_hash"] == base["input_hash"]
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert written["input_hash"] == base["input_hash"]
    assert written["run_options"] == base["run_options"]


def test_lagged_conductance_updates_are_reported(base):
    assert base["solver"]["flow_lagged_updates"] == 0  # exact conductances
    lagged = hmpnm.run(_case(), conductance_tol=0.5).summary
    assert lagged["solver"]["flow_lagged_updates"] > 0
    assert lagged["run_options"]["conductance_tol"] == 0.5


def test_an_auto_run_hashes_the_request_and_records_the_run_it_chose():
    auto = _case().replace(**{"run.fidelity": "auto"})
    s = hmpnm.run(auto).summary
    assert s["input_hash"] == row_hash(auto, {})
    ran = s["fidelity"]["ran"]
    assert ran["input_hash"] != s["input_hash"]
    assert ran["run_options"]["refine_coupling"] is False  # auto runs its rung unrefined
    assert ran["run_options"]["conductance_tol"] == s["fidelity"]["conductance_tol"]


def test_cli_hash_ignores_outputs_and_workers_and_follows_the_conductance_tol(cli, tmp_path):
    """`hmpnm run` with other output options gives the same hash; --conductance-tol
    another; a sweep of the same case, on one worker or two, the first one."""
    common = ("S17", "--backend", "spring", "--set", "network.n=6", "--quiet")
    hashes = {}
    for name, extra in {
        "a": (),
        "b": ("--no-vtk", "--no-figures"),
        "tol": ("--conductance-tol", "0.01"),
    }.items():
        res = cli("run", *common, "--out", str(tmp_path / name), *extra, cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        hashes[name] = json.loads((tmp_path / name / "summary.json").read_text())["input_hash"]
    assert hashes["a"] == hashes["b"] != hashes["tol"]
    for workers in ("1", "2"):
        out = tmp_path / f"sweep{workers}"
        res = cli("sweep", *common, "--workers", workers, "--out", str(out), cwd=tmp_path)
        assert res.returncode == 0, res.stderr
        (row,) = (out / "rows").glob("S17@*.json")
        assert json.loads(row.read_text())["input_hash"] == hashes["a"]
        summary = json.loads((out / "runs" / "S17" / "summary.json").read_text())
        assert summary["input_hash"] == hashes["a"]
