"""`--fidelity auto`: the choice, its record, its check, and that it keeps the answer."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import hmpnm
from hmpnm.case import paper
from hmpnm.jobs.fidelity import choose

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))


def test_choice_rules_and_reasons():
    _, rec, _ = choose(paper("S13"))  # Q = 1e-12
    assert rec["flow_mode"] == "quasi-static" and "Ca" in rec["reason"]
    _, rec, _ = choose(paper("S1"))  # both ratios far below the bounds
    assert rec["backend"] == "rigid"
    c, rec, tol = choose(paper("S17"))
    assert rec["backend"] == "spring" and rec["coupling_pressure_tol_Pa"] > 0 and tol > 0
    assert c.run.fidelity == "fixed"
    _, rec, _ = choose(paper("S17").replace(**{"run.backend": "yade"}))
    assert rec["backend"] == "yade"  # a DEM backend only when asked


def test_summary_records_the_choice(tmp_path):
    r = hmpnm.run(paper("S17").replace(**{"network.n": 12}), fidelity="auto", out=tmp_path / "o")
    f = r.summary["fidelity"]
    assert f["mode"] == "auto" and f["backend"] == "spring" and f["reason"]
    import json

    assert json.loads((tmp_path / "o" / "summary.json").read_text())["fidelity"]["reason"]


def test_rigid_choice_is_checked_and_escalated():
    """S40 looks harmless by its ratios but its fast fingering loads the grains: the
    one-way spring check catches it and the case is run on spring."""
    s = hmpnm.run(paper("S40"), fidelity="auto").summary
    assert s["fidelity"]["backend"] == "spring"
    assert "escalated" in s["fidelity"]
    assert s["deformed"] is True


@pytest.mark.parametrize("n", [14])
def test_auto_sweep_keeps_every_deformed_answer(tmp_path, n):
    from bench_fidelity import compare

    from hmpnm.jobs.sweep import sweep

    ids = ["S1", "S3", "S13", "S16", "S17", "S40", "S48"]
    cs = [paper(i).replace(**{"network.n": n}) for i in ids]
    ref = sweep(
        cs, tmp_path / "ref", executor="serial", save_runs=False, backend="spring", coupling_every=1
    )
    auto = sweep(cs, tmp_path / "auto", executor="serial", save_runs=False, fidelity="auto")
    t = compare(ref.table, auto.table)
    assert t["deformed_every_event"].sum() >= 2  # the check has deformed cases to keep
    assert t["same_deformed"].all(), t
    assert t["ok"].all(), t
