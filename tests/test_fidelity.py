"""`--fidelity auto`: the measured rule, its record, its run-time climbs, and that
it keeps the DEM reference's answer."""

from __future__ import annotations

import json
import re

import pytest

import hmpnm
from hmpnm.case import paper
from hmpnm.jobs import fidelity
from hmpnm.jobs.fidelity import choose, load_regime, measured_rung


def _row(
    case,
    regime,
    rung,
    err,
    same=True,
    flagged=False,
    model=None,
    method=None,
    wall=1.0,
    converged=True,
    failed="",
    interval=12,
    n=20,
):
    return {
        "case": case,
        "n": n,
        "load_regime": regime,
        "rung": rung,
        "method": method or f"{rung}, every event",
        "coupling_every": 1,
        "pressure_tol_pc": None,
        "conductance_tol": 0.0,
        "err_max_u": err,
        "model_err_max_u": err if model is None else model,
        "same_deformed": same,
        "flagged": flagged,
        "wall_s": wall,
        "reference_interval": interval,
        "reference_converged": converged,
        "failed": failed,
    }


def test_load_regime_from_the_pressure_ratios_over_their_bounds():
    # Pc/Pfrac, Pv/Pfrac: S1 7.5e-4, 7.2e-7; S30 0.036, 1.1e-6; S3 7.5e-4, 2.0e-3;
    # S16 0.036, 0.0107; over the bounds 0.1 and 0.01.
    assert load_regime(paper("S1")) == "none"  # 0.0075, 7e-5: both < 0.05
    assert load_regime(paper("S30")) == "capillary"  # 1e-4 < 0.1 × 0.36
    assert load_regime(paper("S3")) == "drag"  # 0.0075 < 0.1 × 0.20
    assert load_regime(paper("S16")) == "mixed"  # 0.36 and 1.07


def test_rule_takes_the_lowest_rung_within_the_measured_error():
    t = fidelity.DEFAULT  # max_u_error 0.10
    table = [
        _row("A", "capillary", "rigid", 1.0),
        _row("A", "capillary", "spring", 0.099),
        _row("A", "capillary", "contact", 0.001),
        _row("B", "mixed", "spring", 0.5),
        _row("B", "mixed", "contact", 0.002),
        _row("C", "mixed", "spring", 0.05, same=False),
        _row("C", "mixed", "contact", 0.9, flagged=True),  # it said so: the run climbs
        _row("D", "drag", "spring", 0.02),
        _row("D", "drag", "contact", 0.2),
        _row("E", "drag", "contact", 0.01),
    ]
    assert measured_rung("capillary", table, t)[0] == "spring"
    assert measured_rung("mixed", table, t)[0] == "contact"
    assert measured_rung("drag", table, t)[0] == "spring"
    assert measured_rung("drag", table, t, above="spring")[0] == "dem"  # D's contact 20 %
    assert measured_rung("mixed", table, t, above="contact")[0] == "dem"
    # a regime nobody measured is judged on every row: spring fails B, contact D
    assert measured_rung("none", table, t)[0] == "dem"
    tight = fidelity.AutoThresholds(max_u_error=0.01)
    assert measured_rung("capillary", table, tight)[0] == "contact"


def test_rule_needs_the_models_own_error_small_not_a_lucky_coupling():
    """spring every 25 within 7 % of DEM while spring every event is 68 % off (S1's
    numbers): the coarse coupling's error cancels the model's; it must not count."""
    table = [
        _row("S1", "none", "spring", 0.074, model=0.68, method="spring, every 25", wall=0.04),
        _row("S1", "none", "spring", 0.68, method="spring, every event", wall=0.07),
        _row("S1", "none", "contact", 0.19, model=0.012, method="contact, every 25", wall=0.06),
        _row("S1", "none", "contact", 0.012, method="contact, Δp > 3·Pc", wall=0.065),
        _row("S1", "none", "contact", 0.012, method="contact, every event", wall=0.15),
    ]
    rung, config, _ = measured_rung("none", table)
    assert (rung, config["method"]) == ("contact", "contact, Δp > 3·Pc")  # the faster one
    all_flagged = [_row("X", "none", "contact", 9.0, flagged=True)]
    assert measured_rung("none", all_flagged)[0] == "dem"  # no evidence it ever works


def test_an_unconverged_reference_never_supports_a_rung():
    """S1's reference is flagged unconverged in the chart: its rows count neither
    for nor against a rung (nor for DEM's interval); the regime is judged on the
    converged rows instead."""
    table = [
        _row("S1", "none", "spring", 0.01, converged=False, interval=1),
        _row("S1", "none", "contact", 0.01, converged=False, interval=1),
        _row("B", "mixed", "spring", 0.5),
        _row("B", "mixed", "contact", 0.002),
    ]
    rung, _, used = measured_rung("none", table)
    assert rung == "contact" and [r["case"] for r in used] == ["B"]
    assert fidelity.dem_interval("none", table) == 12
    converged = [{**r, "reference_converged": True} for r in table]
    assert measured_rung("none", converged)[0] == "spring"  # what S1 alone would say
    assert fidelity.dem_interval("none", converged) == 1
    # the shipped chart: at n = 20 S1's reference is the unconverged one (every
    # halving to every event moved it ≥ 2 %); at n = 50 S16's (every LIGGGHTS run of
    # its ladder is outside validity, so no pair is judged), and each is left out
    rows = fidelity.model_errors()
    bad = {
        n: {r["case"] for r in rows if r["n"] == n and not r["reference_converged"]}
        for n in (20, 50)
    }
    assert bad == {20: {"S1"}, 50: {"S16"}}
    for n, cid in ((20, "S1"), (50, "S16")):
        _, rec, _ = choose(paper(cid).replace(**{"network.n": n}))
        assert f"{cid} left out: its DEM reference is not converged" in rec["reason"]
        assert rec["measured"] and all(r["case"] != cid for r in rec["measured"])


def test_a_run_is_judged_on_the_measurements_at_its_own_size():
    """A table where spring is within 10 % at n = 20 but 30 % off at n = 50: a run at
    n = 50 climbs to contact, one at n = 20 stays on spring, and each reason names the
    size it was judged on; a larger run is judged on the largest size, said to be
    extrapolated, and one between two sizes on the nearer (the larger when equally near)."""
    table = [
        _row("S17", "mixed", "spring", 0.05, n=20),
        _row("S17", "mixed", "contact", 0.01, n=20),
        _row("S17", "mixed", "spring", 0.30, n=50),
        _row("S17", "mixed", "contact", 0.02, n=50),
    ]
    case = paper("S17")
    assert load_regime(case) == "mixed"
    at = {}
    for n in (20, 50, 100, 30, 35):
        _, rec, _ = choose(case.replace(**{"network.n": n}), table=table)
        at[n] = rec
        assert {r["n"] for r in rec["measured"]} == {rec["measured_n"]}, n
    assert (at[20]["rung"], at[20]["measured_n"]) == ("spring", 20)
    assert (at[50]["rung"], at[50]["measured_n"]) == ("contact", 50)
    assert "(judged on the n = 20 measurements) is spring" in at[20]["reason"]
    assert "(judged on the n = 50 measurements) is contact" in at[50]["reason"]
    assert "extrapolated" not in at[20]["reason"] + at[50]["reason"]
    assert at[100]["rung"] == "contact" and (
        "(judged on the n = 50 measurements; extrapolated: measured at n ≤ 50, "
        "applied at n = 100) is contact" in at[100]["reason"]
    )
    assert (at[30]["measured_n"], at[35]["measured_n"]) == (20, 50)
    assert "the measured size nearest n = 30" in at[30]["reason"]
    small = fidelity.at_size(12, table)
    assert small.n == 20 and "measured at n ≥ 20, applied at n = 12" in small.note


def test_a_table_without_its_lattice_sizes_is_refused(tmp_path):
    """Rows that do not say at which n they were measured cannot be matched to a run:
    a CSV without an ``n`` column, or rows without it, are refused by name."""
    shipped = fidelity.data_path(fidelity.MODEL_ERRORS)
    header = shipped.read_text().splitlines()[0]
    assert header.split(",")[:2] == ["case", "n"]  # the shipped table has it
    cols = header.split(",")
    bare = tmp_path / "model_errors.csv"
    bare.write_text(",".join(c for c in cols if c != "n") + "\n")
    with pytest.raises(ValueError, match=r"model_errors.csv: no 'n' column"):
        fidelity.model_errors(bare)
    rows = [{k: v for k, v in _row("S17", "mixed", "spring", 0.05).items() if k != "n"}]
    with pytest.raises(ValueError, match=r"rows without 'n'"):
        choose(paper("S17"), table=rows)


def test_a_failed_measurement_never_supports_a_rung():
    """A chart row whose measurement raised is flagged, but unlike a run that said it
    left its model it is no answer: its configuration is not supported."""
    flagged = [
        _row("A", "mixed", "contact", 9.0, flagged=True),
        _row("B", "mixed", "contact", 0.01),
    ]
    assert measured_rung("mixed", flagged)[0] == "contact"
    failed = [{**flagged[0], "failed": "RuntimeError: factor is exactly singular"}, flagged[1]]
    assert measured_rung("mixed", failed)[0] == "dem"


def _no_dem_engine(monkeypatch):
    from hmpnm.backends import get

    for name in fidelity.DEM_ENGINES:
        cls = get(name)
        monkeypatch.setattr(cls, "available", classmethod(lambda c: False))
        monkeypatch.setattr(cls, "unavailable_reason", classmethod(lambda c: f"no {c.name} here"))
    assert fidelity.dem_engine() is None


def test_without_a_dem_engine_the_reason_says_contact_ran_in_its_place(monkeypatch):
    _no_dem_engine(monkeypatch)
    table = [_row("B", "mixed", "spring", 0.5), _row("B", "mixed", "contact", 0.5)]
    monkeypatch.setattr(fidelity, "model_errors", lambda: table)
    chosen, rec, _ = choose(paper("S17"))
    assert rec["rung"] == "contact" and rec["backend"] == "contact"
    assert chosen.run.backend == "contact"
    assert (
        "no DEM engine is installed (liggghts: no liggghts here; yade: no yade here), "
        "so contact ran in its place" in rec["reason"]
    )
    assert "is dem" not in rec["reason"] and "DEM (" not in rec["reason"]


def test_a_climb_without_a_dem_engine_says_contact_ran_in_its_place(monkeypatch):
    """A rigid choice whose spring check fails climbs; with nothing measured above
    rigid the next rung is DEM, and with no DEM engine contact runs, said so."""
    _no_dem_engine(monkeypatch)
    monkeypatch.setattr(fidelity, "model_errors", lambda: [_row("B", "mixed", "rigid", 0.0)])
    s = hmpnm.run(paper("S17").replace(**{"network.n": 12}), fidelity="auto").summary
    f = s["fidelity"]
    assert f["rung"] == "contact" and f["backend"] == s["backend"] == "contact"
    assert "one-way spring estimate" in f["escalated"]
    assert (
        "no DEM engine is installed (liggghts: no liggghts here; yade: no yade here), "
        "so contact runs in its place: rerun on contact" in f["escalated"]
    )


@pytest.mark.parametrize("n", [20, 50])
def test_shipped_table_choice_follows_its_measurements(n):
    rows = [r for r in fidelity.model_errors() if r["n"] == n]
    assert {r["rung"] for r in rows} == set(fidelity.RUNGS)
    usable = [r for r in rows if r["reference_converged"]]
    for cid in ("S1", "S3", "S16", "S17", "S30"):
        _, rec, _ = choose(paper(cid).replace(**{"network.n": n}))
        assert rec["measured_n"] == n
        lower = fidelity.RUNGS[: fidelity.RUNGS.index(rec["rung"])]
        mine = [r for r in usable if r["load_regime"] == rec["load_regime"]] or usable
        for rung in lower:  # every configuration below the choice failed some case
            configs = {r["method"] for r in mine if r["rung"] == rung}
            for method in configs:
                assert any(
                    not r["flagged"]
                    and (
                        not r["same_deformed"]
                        or r["err_max_u"] > 0.10
                        or r["model_err_max_u"] > 0.10
                    )
                    for r in mine
                    if r["method"] == method
                ), (cid, method)
        assert rec["measured"]
        # judged on its regime's rows at its size, or every such row where the regime
        # has none with a converged reference (n = 20: S1's "none")
        assert all(r["reference_converged"] and not r["failed"] for r in rec["measured"])
        assert all(r["n"] == n for r in rec["measured"])
        own = [r for r in rec["measured"] if r["load_regime"] == rec["load_regime"]]
        assert own == rec["measured"] or ((n, cid) == (20, "S1") and not own), cid


def test_shipped_table_picks_contact_in_every_regime_at_both_sizes():
    """What the committed rows give (data/model_errors.csv).  Spring's model error is
    35-178 % on every converged case at both sizes, rigid's 100 %: contact in every
    regime.  n = 20: contact every 25 everywhere (Δp > 3·Pc is 10.7 % off on S30, so
    it fails "none", judged on all four converged cases; S16's every-25 run flagged
    itself).  n = 50: capillary and mixed take Δp > 3·Pc, within 10 % on S30 (9.4 %,
    model 7.7 %) and S17 (0.14 %, S16 left out) and faster than every 25 there
    (1.2 s vs 6.4 s, 3.9 s vs 6.5 s); drag keeps every 25 (S3: Δp 6.2 s vs 2.4 s);
    none takes Δp > 3·Pc on S1 (0.91 %, 0.68 s vs 0.73 s)."""
    want = {
        20: {r: "contact, every 25" for r in ("capillary", "drag", "mixed", "none")},
        50: {
            "capillary": "contact, Δp > 3·Pc",
            "drag": "contact, every 25",
            "mixed": "contact, Δp > 3·Pc",
            "none": "contact, Δp > 3·Pc",
        },
    }
    rows = fidelity.model_errors()
    for n, regimes in want.items():
        sized = fidelity.at_size(n, rows).rows
        for regime, method in regimes.items():
            rung, config, _ = measured_rung(regime, sized)
            assert (rung, config["method"]) == ("contact", method), (n, regime)
    # DEM's interval, where contact climbs: the finest its regime's references needed
    # (n = 50 mixed: S17's 12, S16's unconverged ladder left out)
    assert fidelity.dem_interval("mixed", fidelity.at_size(20, rows).rows) == 6
    assert fidelity.dem_interval("mixed", fidelity.at_size(50, rows).rows) == 12


def test_choice_records_flow_mode_and_kept_dem():
    _, rec, _ = choose(paper("S13"))  # Q = 1e-12
    assert rec["flow_mode"] == "quasi-static" and "Ca" in rec["reason"]
    _, rec, _ = choose(paper("S17").replace(**{"run.backend": "yade"}))
    assert rec["backend"] == "yade"  # a DEM backend asked for is kept


def test_summary_records_the_choice(tmp_path):
    r = hmpnm.run(paper("S17").replace(**{"network.n": 12}), fidelity="auto", out=tmp_path / "o")
    f = r.summary["fidelity"]
    assert f["mode"] == "auto" and f["rung"] in (*fidelity.RUNGS, "dem") and f["reason"]
    saved = json.loads((tmp_path / "o" / "summary.json").read_text())["fidelity"]
    assert saved["reason"] and saved["thresholds"]["max_u_error"] == 0.10


def test_rigid_choice_is_checked_and_escalated(monkeypatch):
    """S40 looks harmless by its ratios but its fast fingering loads the grains: with
    a table that lets rigid through, the one-way spring check catches it and the
    case climbs to the next rung the table allows."""
    table = [_row("X", "none", "rigid", 0.0), _row("X", "none", "spring", 0.0)]
    table[1].update(method="spring, Δp > 3·Pc", pressure_tol_pc=3.0, conductance_tol=0.01)
    monkeypatch.setattr(fidelity, "model_errors", lambda: table)
    assert load_regime(paper("S40")) == "none"
    s = hmpnm.run(paper("S40"), fidelity="auto").summary
    assert s["fidelity"]["backend"] == "spring"
    assert "one-way spring estimate" in s["fidelity"]["escalated"]
    assert s["deformed"] is True


@pytest.mark.requires_liggghts
@pytest.mark.parametrize("cid", ["S17", "S3"])
def test_auto_keeps_the_dem_answer_within_10_percent(cid):
    """At n = 12 auto's max |u| is within 10 % of LIGGGHTS coupled every 3 events and
    its deformed verdict is LIGGGHTS's (the bench's claim, on a smaller lattice)."""
    case = paper(cid).replace(**{"network.n": 12})
    ref = hmpnm.run(case, backend="liggghts", coupling_every=3, refine_coupling=False).summary
    s = hmpnm.run(case, fidelity="auto").summary
    assert s["deformed"] == ref["deformed"]
    u, u_ref = s["max_displacement_m"], ref["max_displacement_m"]
    assert abs(u - u_ref) <= 0.10 * u_ref, (u, u_ref, s["fidelity"]["backend"])


def test_shipped_table_is_the_committed_charts_measurement():
    """data/model_errors.csv is model_errors() of docs/data/speed_accuracy.csv: the
    rule reads what the chart measured, not numbers edited by hand."""
    from pathlib import Path

    import pandas as pd

    from hmpnm.case.resources import data_path
    from hmpnm.studies.speed_accuracy import model_errors

    chart = Path(__file__).resolve().parent.parent / "docs" / "data" / "speed_accuracy.csv"
    text = {"failed": str, "rung": str}  # an all-empty column would read as float
    table = pd.read_csv(chart, keep_default_na=False, na_values=[""], dtype=text)
    table["failed"] = table["failed"].fillna("")
    table["rung"] = table["rung"].fillna("")
    derived = model_errors(table)
    shipped = pd.read_csv(data_path("model_errors.csv"), dtype={"failed": str})
    shipped["failed"] = shipped["failed"].fillna("")
    pd.testing.assert_frame_equal(
        derived.reset_index(drop=True), shipped, check_dtype=False, rtol=1e-12
    )


@pytest.mark.slow
@pytest.mark.requires_liggghts
def test_contact_that_does_not_converge_climbs_to_dem(monkeypatch):
    """S16 at n = 20 where contact does not converge (forced here, so that the test
    does not hang on what contact's solver does on S16): auto records it and
    answers with LIGGGHTS, which finds the pack deformed and rearranged."""
    from hmpnm.backends.contact import ContactBackend
    from hmpnm.errors import MechanicsDidNotConverge

    def fail(self):
        raise MechanicsDidNotConverge("contact: forced by the test")

    monkeypatch.setattr(ContactBackend, "solve", fail)
    s = hmpnm.run(paper("S16").replace(**{"network.n": 20}), fidelity="auto").summary
    f = s["fidelity"]
    assert f["backend"] == "liggghts" and f["rung"] == "dem"
    assert "contact" in f["escalated"]
    assert s["deformed"] is True and s["rearranged"] is True


def test_model_errors_flag_a_run_whose_mechanics_stopped_past_validity():
    """A chart row whose mechanics stopped past the model's validity (S16 on contact
    every 25 at n = 20: a grain of the fractured pack moved one diameter) is
    flagged, like an unstable one; a valid row is not."""
    import numpy as np
    import pandas as pd

    from hmpnm.studies.speed_accuracy import model_errors

    base = {
        "case": "S16",
        "n": 20,
        "load_regime": "mixed",
        "rung": "contact",
        "pressure_tol_pc": np.nan,
        "conductance_tol": 0.0,
        "err_max_u": 0.17,
        "same_deformed": True,
        "failed": "",
        "unstable": False,
        "wall_s": 0.6,
        "max_displacement_m": 2.0e-3,
        "deformed": True,
        "reference": "liggghts, every 6",
        "reference_interval": 6,
        "reference_converged": True,
        "reference_change": 0.0125,
        "reference_dem_tol": 1e-5,
        "is_reference": False,
        "valid": True,
        "mechanics_stopped_at_event": np.nan,
    }
    rows = [
        {**base, "method": "contact, every event", "coupling_every": 1, "err_max_u": 0.01},
        {
            **base,
            "method": "contact, every 25",
            "coupling_every": 25,
            "valid": False,
            "mechanics_stopped_at_event": 25,
        },
        {
            **base,
            "rung": "",
            "backend": "liggghts",
            "method": "liggghts, every 6",
            "coupling_every": 6,
            "is_reference": True,
            "err_max_u": 0.0,
        },
    ]
    table = pd.DataFrame(rows)
    table["backend"] = table["backend"].fillna("contact")
    m = model_errors(table).set_index("method")
    assert not m.loc["contact, every event", "flagged"]
    assert m.loc["contact, every 25", "flagged"]


@pytest.mark.slow
@pytest.mark.requires_liggghts
def test_contact_stopped_past_validity_climbs_to_dem(monkeypatch):
    """S16 at n = 20 on contact every 25 events leaves the model's validity
    (docs/speed_accuracy.md); auto, given a table that picks that configuration, does
    not return it: it climbs to LIGGGHTS, whose run is valid.  Which flag the contact
    run raises first depends on round-off at S16's limit point (the landed CI run:
    its mechanics stopped past validity; on this machine, the same code: a limit
    point at event 100), so either escalation reason is the claim."""
    table = [
        _row("S17", "mixed", "contact", 0.001, method="contact, every 25"),
        _row("S16", "mixed", "contact", 0.17, flagged=True, method="contact, every 25"),
    ]
    for r in table:
        r.update(coupling_every=25, reference_interval=6)
    monkeypatch.setattr(fidelity, "model_errors", lambda: table)
    s = hmpnm.run(paper("S16").replace(**{"network.n": 20}), fidelity="auto").summary
    f = s["fidelity"]
    assert f["backend"] == "liggghts" and f["rung"] == "dem" and f["coupling_every"] == 6
    assert re.fullmatch(
        r"contact (stopped past the model's validity|turned unstable \(a limit point, "
        r"event \d+\)).*: rerun on liggghts",
        f["escalated"],
    ), f["escalated"]
    assert s["valid"] is True and s["mechanics_stopped_at_event"] is None
