"""A flow solve that fails after the mechanics left the model's validity ends the
run there, outside validity, its failure named; inside validity it is raised.
(S17 at n = 8 on contact: coupled at event 25, 32 events to breakthrough.)"""

from __future__ import annotations

import numpy as np
import pytest

import hmpnm
from hmpnm.case import paper
from hmpnm.coupling.loop import _Loop
from hmpnm.errors import FlowDidNotConverge

SMALL = paper("S17").replace(**{"network.n": 8})


def _fail_at_event(monkeypatch, k: int, *, fill_first: bool = False) -> dict:
    """The k-th flow event raises FlowDidNotConverge, before its pore fills or, with
    ``fill_first``, after it; returns the call counter (reset it to run again)."""
    step = _Loop.flow_event
    calls = {"n": 0}

    def failing(self):
        calls["n"] += 1
        ev = step(self) if fill_first or calls["n"] != k else None
        if calls["n"] == k:
            raise FlowDidNotConverge("the solve did not converge (injected)")
        return ev

    monkeypatch.setattr(_Loop, "flow_event", failing)
    return calls


def _stop_at_first_coupling(monkeypatch) -> None:
    """An overlap of 0.6 radii, past Hertz's range, at the first coupling step: the
    validity limits stop the mechanics there."""
    stop = _Loop.stop_if_outside

    def stop_now(self, ev):
        radius = float(np.max(self.network.grain_radius))
        self.out.max_overlap = max(self.out.max_overlap, 0.6 * radius)
        stop(self, ev)

    monkeypatch.setattr(_Loop, "stop_if_outside", stop_now)


def test_a_flow_failure_while_the_mechanics_runs_is_raised(monkeypatch):
    """Inside validity a flow solve that does not converge is a solver failure:
    raised, never an end of the run."""
    _fail_at_event(monkeypatch, 30)
    with pytest.raises(FlowDidNotConverge, match="injected"):
        hmpnm.run(SMALL, backend="contact")


def test_a_flow_failure_after_the_mechanics_stopped_ends_the_run_and_the_cli_says_so(
    monkeypatch, tmp_path, capsys
):
    """The mechanics stopped by its validity limits at the first coupling step, then
    a flow solve fails before its pore fills: the run ends there without
    breakthrough, stop_reason naming the error and the event the mechanics stopped
    at; `hmpnm run` exits 3 (outside validity) and says the flow failed."""
    from hmpnm.cli import main

    _stop_at_first_coupling(monkeypatch)
    calls = _fail_at_event(monkeypatch, 30)
    s = hmpnm.run(SMALL, backend="contact").summary
    assert not s["breakthrough"] and not s["valid"]
    assert s["mechanics_stopped_at_event"] == 25 and s["events"] == 29
    assert s["stop_reason"].startswith("the flow failed on the grains held since the")
    assert "(injected)" in s["stop_reason"] and "Hertz's range" in s["stop_reason"]
    assert "final state holds" not in s["stop_reason"]  # (it failed before filling)
    calls["n"] = 0
    code = main(["run", "S17", "--set", "network.n=8", "--out", str(tmp_path / "out")])
    assert code == 3
    assert "until it failed" in capsys.readouterr().err


def test_a_flow_failure_after_a_pore_filled_says_the_final_state_holds_it(monkeypatch):
    """A flow solve can fail after its event filled a pore (the pressure matrix's
    factorization after the invasion): the final state then holds that fill, which
    the history has not, and stop_reason says so."""
    _stop_at_first_coupling(monkeypatch)
    _fail_at_event(monkeypatch, 30, fill_first=True)
    s = hmpnm.run(SMALL, backend="contact").summary
    assert not s["breakthrough"] and not s["valid"]
    assert s["stop_reason"].endswith("the final state holds the pore that event filled")
