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


def test_chart_command_takes_several_lattice_sizes():
    """`--n 20,50` asks for both sizes (comma-separated, as the CLI's other lists);
    a size outside the case schema's range of network.n, or one named twice, is
    refused naming the range."""
    import pytest

    from hmpnm.case.schema import number_field
    from hmpnm.cli.parser import build_parser

    p = build_parser()
    assert p.parse_args(["chart", "speed-accuracy"]).n == [20]
    assert p.parse_args(["chart", "speed-accuracy", "--n", "20,50"]).n == [20, 50]
    rng = number_field("network", "n").range
    too_big = int(rng.hi) + 1
    with pytest.raises(Exception, match=rf"{too_big}: allowed range is \[{int(rng.lo)}, "):
        p.parse_args(["chart", "speed-accuracy", "--n", f"20,{too_big}"])
    with pytest.raises(Exception, match="20 named twice"):
        p.parse_args(["chart", "speed-accuracy", "--n", "20,20"])


def _two_size_table():
    """A chart table of one case at n = 20 and n = 50: its every-event spring run is
    10 % off at n = 20 and 40 % off at n = 50, the coarse run 5 % off at both."""
    import numpy as np
    import pandas as pd

    rows = []
    for n, model in ((20, 0.10), (50, 0.40)):
        base = {
            "case": "S17",
            "regime": "mixed",
            "n": n,
            "load_regime": "mixed",
            "backend": "spring",
            "flow_mode": "dynamic",
            "pressure_tol_pc": np.nan,
            "conductance_tol": 0.0,
            "failed": "",
            "unstable": False,
            "wall_s": 0.1 * n,
            "max_displacement_m": 1e-4 * n,
            "deformed": False,
            "same_deformed": True,
            "reference": "liggghts, every 12",
            "reference_interval": 12,
            "reference_converged": True,
            "reference_change": 0.01,
            "reference_dem_tol": 1e-5,
            "is_reference": False,
            "valid": True,
            "error": 0.05,
            "pareto": True,
        }
        rows += [
            {
                **base,
                "rung": "spring",
                "method": "spring, every event",
                "coupling_every": 1,
                "err_max_u": model,
            },
            {
                **base,
                "rung": "spring",
                "method": "spring, every 25",
                "coupling_every": 25,
                "err_max_u": 0.05,
            },
            {
                **base,
                "rung": "",
                "backend": "liggghts",
                "method": "liggghts, every 12",
                "coupling_every": 12,
                "err_max_u": 0.0,
                "is_reference": True,
                "max_displacement_m": 2e-4 * n,
            },
        ]
    return pd.DataFrame(rows)


def test_model_errors_keep_each_size_apart():
    """Each size's rows take their model error and reference from the same size."""
    m = sa.model_errors(_two_size_table()).set_index(["n", "method"])
    assert m.loc[(20, "spring, every 25"), "model_err_max_u"] == 0.10
    assert m.loc[(50, "spring, every 25"), "model_err_max_u"] == 0.40
    assert m.loc[(20, "spring, every 25"), "reference_max_displacement_m"] == 2e-4 * 20
    assert m.loc[(50, "spring, every 25"), "reference_max_displacement_m"] == 2e-4 * 50


def test_chart_draws_a_row_of_panels_per_size():
    """Two sizes of one case: four panels (worst error and max |u| alone, per size),
    each titled with its size."""
    from hmpnm.io.figures import speed_accuracy_chart

    fig = speed_accuracy_chart(_two_size_table())
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert len(titles) == 4
    assert sum("n = 20" in x for x in titles) == 2 and sum("n = 50" in x for x in titles) == 2
