"""The speed–accuracy chart's reference ladder: its DEM relaxation tolerance."""

from __future__ import annotations

from types import SimpleNamespace

from hmpnm.case import paper
from hmpnm.studies import speed_accuracy as sa


def _fake_runs(monkeypatch, fails_at: float | None, invalid_at: tuple[int, ...] = ()):
    """Replace the timed run by one that records each run's [dem] unbalanced_tol and
    interval, fails at ``fails_at``, and returns max |u| = 1 mm + 0.1 mm / interval
    (so halving 25 → 12 moves it 0.4 %, under the 2 % rule); the runs at the
    intervals ``invalid_at`` are outside the model's validity."""
    seen: list[tuple[float, int]] = []

    def timed(case, m):
        tol = case.dem.unbalanced_tol
        seen.append((tol, m.coupling_every))
        if fails_at is not None and tol == fails_at:
            return None, "MechanicsDidNotConverge: stalled", 0.1
        u = 1e-3 + 1e-4 / m.coupling_every
        valid = m.coupling_every not in invalid_at
        return SimpleNamespace(summary={"max_displacement_m": u, "valid": valid}), None, 0.1

    monkeypatch.setattr(sa, "_timed", timed)
    return seen


def test_reference_ladder_relaxes_to_the_requested_dem_tolerance(monkeypatch):
    """Every ladder run is at the requested 1e-5, not the case's default 1e-3."""
    seen = _fake_runs(monkeypatch, fails_at=None)
    case = paper("S17").replace(**{"network.n": 20})
    assert case.dem.unbalanced_tol == 1e-3
    ref = sa.converged_reference(case, "liggghts", dem_tol=1e-5)
    assert seen == [(1e-5, 25), (1e-5, 12)]
    assert ref["dem_tol"] == 1e-5 and ref["dem_tol_note"] == ""
    assert ref["case"].dem.unbalanced_tol == 1e-5 and ref["interval"] == 12


def test_reference_ladder_falls_back_to_the_cases_tolerance_where_it_does_not_settle(
    monkeypatch,
):
    """Where the first run fails at 1e-5 (S16's stalled relaxation), the whole ladder
    runs at the case's own 1e-3 and says so."""
    seen = _fake_runs(monkeypatch, fails_at=1e-5)
    case = paper("S16").replace(**{"network.n": 20})
    ref = sa.converged_reference(case, "liggghts", dem_tol=1e-5)
    assert seen == [(1e-5, 25), (1e-3, 25), (1e-3, 12)]
    assert ref["dem_tol"] == 1e-3 and ref["dem_tol_requested"] == 1e-5
    assert "1e-05" in ref["dem_tol_note"] and "stalled" in ref["dem_tol_note"]


def test_chart_command_passes_the_reference_tolerance():
    """`hmpnm chart speed-accuracy` defaults the reference's tolerance to the
    study's 1e-5, takes another, and rejects one outside (0, 1)."""
    import pytest

    from hmpnm.cli.parser import build_parser

    p = build_parser()
    assert p.parse_args(["chart", "speed-accuracy"]).reference_dem_tol == sa.REF_DEM_TOL == 1e-5
    args = p.parse_args(["chart", "speed-accuracy", "--reference-dem-tol", "1e-4"])
    assert args.reference_dem_tol == 1e-4
    with pytest.raises(Exception, match=r"allowed range is \(0, 1\)"):
        p.parse_args(["chart", "speed-accuracy", "--reference-dem-tol", "0"])


def test_a_pair_with_a_run_outside_validity_is_not_judged_converged(monkeypatch):
    """25 → 12 moves 0.4 % (under 2 %) but the every-25 run is outside validity
    (grains held at a limit can agree by construction): the ladder halves on to 6."""
    seen = _fake_runs(monkeypatch, fails_at=None, invalid_at=(25,))
    case = paper("S17").replace(**{"network.n": 20})
    ref = sa.converged_reference(case, "liggghts", dem_tol=1e-5)
    assert [k for _, k in seen] == [25, 12, 6]
    assert ref["interval"] == 6 and ref["converged"]
