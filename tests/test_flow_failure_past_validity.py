"""A flow solve that fails after the mechanics left the model's validity ends the
run there, outside validity, its failure named; inside validity it is raised."""

from __future__ import annotations

import pytest

import hmpnm
from hmpnm.case import on_seed, paper
from hmpnm.coupling.loop import _Loop
from hmpnm.errors import FlowDidNotConverge


def test_s8_random_pack_flow_failure_on_the_held_grains_ends_the_run_outside_validity():
    """S8 on the random pack of seed 2 at n = 20: at event 25 the damped dynamics
    takes the fracturing pack to an equilibrium 12.9 grain diameters away with an
    overlap of 1.08 radii, past Hertz's range; the mechanics stops there, and on
    those grains the fixed network's flow fails at event 157.  The run ends there:
    no breakthrough, outside validity, summary.json's stop_reason naming the
    flow's error and where the mechanics stopped (at the AVX2 level the suite
    runs at)."""
    case = on_seed(paper("S8").replace(**{"network.pack": "random", "network.n": 20}), 2)
    s = hmpnm.run(case, backend="contact").summary
    assert not s["valid"] and not s["breakthrough"]
    assert s["mechanics_stopped_at_event"] == 25
    assert "FlowDidNotConverge" in s["stop_reason"]
    assert "stopped at event 25" in s["stop_reason"]
    assert any("Hertz's range" in why for why in s["validity_reasons"])


def test_a_flow_failure_while_the_mechanics_runs_is_raised(monkeypatch):
    """Inside validity a flow solve that does not converge is a solver failure:
    raised, never an end of the run."""
    step = _Loop.flow_event
    calls = {"n": 0}

    def failing(self):
        calls["n"] += 1
        if calls["n"] == 30:
            raise FlowDidNotConverge("active-set solve did not converge (injected)")
        return step(self)

    monkeypatch.setattr(_Loop, "flow_event", failing)
    with pytest.raises(FlowDidNotConverge, match="injected"):
        hmpnm.run(paper("S17").replace(**{"network.n": 8}), backend="contact")
