"""`hmpnm reproduce`: every figure, the agreement table, numbers from the run."""

from __future__ import annotations

import re

import numpy as np
import pandas as pd
import pytest
from conftest import assert_png_not_blank, run_cli


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "r"
    res = run_cli("reproduce", "--out", str(out), "--n", "12", "--quiet", timeout=900)
    assert res.returncode == 0, res.stderr
    return out, res.stdout


FIGURES = (
    "regime_map",
    "regime_map_displacement",
    "saturation_vs_ca",
    "displacement_vs_pmax_over_e",
    "histories",
    "fields",
)


def test_every_figure_is_written_and_not_blank(report):
    out, _ = report
    for name in FIGURES:
        assert_png_not_blank(out / "figures" / f"{name}.png")
        assert f"figures/{name}.png" in (out / "report.md").read_text()


def test_every_figure_has_its_csv(report):
    out, _ = report
    for name in ("regime_map", "saturation_vs_ca", "displacement_vs_pmax_over_e", "histories"):
        assert len(pd.read_csv(out / "figures" / f"{name}.csv")) > 0
    assert len(pd.read_csv(out / "dimensionless_vs_paper.csv")) == 50


def test_agreement_table_covers_the_statements(report):
    out, stdout = report
    a = pd.read_csv(out / "agreement.csv")
    assert len(a) >= 12
    assert set(a["agrees"]) <= {"agree", "disagree", "not checked"}
    dis = a[a["agrees"] == "disagree"]
    assert dis["explanation"].fillna("").str.len().min() > 20 if len(dis) else True
    n_agree = int((a["agrees"] == "agree").sum())
    assert f"{n_agree} statements agree" in stdout


def test_report_numbers_come_from_the_run(report):
    out, _ = report
    md = (out / "report.md").read_text()
    table = pd.read_csv(out / "sweep" / "results.csv", index_col=0)
    assert len(table) == 50 and (table["status"] == "ok").all()
    # the power law quoted equals a fit of the plotted CSV
    m = re.search(r"max \|u\|/d = ([\d.e+-]+) \(P_max/E\)\^([\d.-]+), R² = ([\d.-]+)", md)
    assert m
    d = pd.read_csv(out / "figures" / "displacement_vs_pmax_over_e.csv", index_col=0)
    d = d[d["in_fit"]]
    k, _b = np.polyfit(
        np.log10(d["P_max_over_E"]), np.log10(d["max_displacement_over_diameter"]), 1
    )
    assert float(m.group(2)) == pytest.approx(k, abs=1e-3)
    # the regime map CSV is the sweep's numbers
    rm = pd.read_csv(out / "figures" / "regime_map.csv", index_col=0)
    assert np.allclose(rm["max_displacement_m"], table.loc[rm.index, "max_displacement_m"])
    # the deformed count is of the valid cases: a flagged case is no answer
    ok = table["valid"].astype(bool)
    n_def = int((table["deformed"].astype(bool) & ok).sum())
    assert f"{n_def} of the {int(ok.sum())} valid cases deformed" in md


def _words(r) -> str:
    """A results.csv row's verdict, spelled out here (not by hmpnm.studies.beside)."""
    w = ["deformed" if r["deformed"] else "not deformed"]
    w += ["fractured"] if r["fractured"] else []
    w += ["unstable"] if str(r.get("unstable")) == "True" else []
    w += ["outside validity"] if not r["valid"] else []
    return ", ".join(w)


def test_report_puts_spring_and_contact_verdicts_beside_the_papers(report):
    """Issue 13: the default report runs contact beside spring (every 25 events) and
    puts both verdicts and max |u| beside the paper's stated ones, case by case."""
    out, _ = report
    md = (out / "report.md").read_text()
    assert "## 8. Spring and contact beside the paper" in md
    vt = pd.read_csv(out / "verdicts_beside.csv", index_col=0)
    spring = pd.read_csv(out / "sweep" / "results.csv", index_col=0)
    contact = pd.read_csv(out / "sweep-contact" / "results.csv", index_col=0)
    assert len(vt) == 50 and set(contact["coupling_every"]) == {25}
    for cid in vt.index:
        for name, t in (("spring", spring), ("contact", contact)):
            r = t.loc[cid]
            assert vt.loc[cid, name] == (_words(r) if r["status"] == "ok" else "failed"), cid
            if r["status"] == "ok":
                got = vt.loc[cid, f"{name} max |u| (mm)"]
                assert got == pytest.approx(1e3 * r["max_displacement_m"], rel=1e-12)
    stated = {"S3": "deformed", "S17": "deformed", "S48": "not deformed", "S35": "not deformed"}
    for cid, v in stated.items():
        assert vt.loc[cid, "paper"] == v
    assert pd.isna(vt.loc["S1", "paper"])  # the paper states no verdict for S1
    sc = pd.read_csv(out / "statements_beside.csv", index_col=0)
    assert set(sc["spring"]) | set(sc["contact"]) <= {"agree", "disagree", "not checked"}
    a = pd.read_csv(out / "agreement.csv", index_col=0)
    assert (sc["spring"] == a.loc[sc.index, "agrees"]).all()  # the same checks as §6


# ---------------------------------------------------------------------------------
# issue 12: failures, the backend and coupling that ran, cases outside the model's
# validity, and explanations that do not claim unmeasured causes
# ---------------------------------------------------------------------------------
FAILS, INVALID = "S35", "S3"
NO_ANSWER = "contact: no equilibrium found: the relaxation did not settle"


@pytest.fixture(scope="module")
def patched_report(tmp_path_factory):
    """`hmpnm reproduce --n 6` in this process, with S35 failing fast, S3 outside the
    model's validity and every case coupled every 2 events (the workers are forked,
    so they run the patched function)."""
    from hmpnm.cli import main
    from hmpnm.errors import MechanicsDidNotConverge
    from hmpnm.jobs import rows as sw

    real = sw.run

    def run(case, **kw):
        if case.case_id == FAILS:  # a solver that finds no answer
            raise MechanicsDidNotConverge(f"at event 25: {NO_ANSWER} (marks: step 0: 1 N)")
        result = real(case, **{**kw, "coupling_every": 2})
        bad = case.case_id == INVALID
        result.summary["valid"] = not bad
        result.summary["validity_reasons"] = ["overlap beyond a grain radius"] if bad else []
        return result

    out = tmp_path_factory.mktemp("patched") / "r"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sw, "run", run)
        argv = ["reproduce", "--out", str(out), "--n", "6", "--quiet", "--workers", "2"]
        code = main([*argv, "--beside", "rigid"])  # a backend beside that never fails
    return out, code


def test_reproduce_exits_with_the_failed_cases(patched_report):
    out, code = patched_report
    assert code == 10 + 2  # the spring study's and the run beside it
    md = (out / "report.md").read_text()
    assert f"failed: {FAILS}, {FAILS} (rigid)" in md


def test_report_states_the_backend_and_coupling_that_ran(patched_report):
    out, _ = patched_report
    intro = (out / "report.md").read_text().split("## 1.")[0]
    assert "spring backend" in intro
    assert "every 2 filling events" in intro
    assert "every-event" not in intro and "every filling event" not in intro
    table = pd.read_csv(out / "sweep" / "results.csv", index_col=0)
    ok = table[table["status"] == "ok"]
    assert set(ok["backend"]) == {"spring"} and set(ok["coupling_every"]) == {2}
    beside = pd.read_csv(out / "sweep-rigid" / "results.csv", index_col=0)
    assert set(beside.loc[beside["status"] == "ok", "backend"]) == {"rigid"}


def test_cases_outside_the_validity_are_left_out_of_every_statement(patched_report):
    out, _ = patched_report
    md = (out / "report.md").read_text()
    section = md.split("Outside the model's validity")[1].split("\n## ")[0]
    assert f"{INVALID}: overlap beyond a grain radius" in section
    a = pd.read_csv(out / "agreement.csv").set_index("key")
    assert a.loc["mu_saturation", "agrees"] == "not checked"  # S1, S2, S3
    assert INVALID in a.loc["mu_saturation", "hmpnm"]
    assert a.loc["s46_s35", "agrees"] == "not checked"  # S35 failed
    assert FAILS in a.loc["s46_s35", "hmpnm"]
    checked = a[a["agrees"] != "not checked"]
    assert not checked["hmpnm"].str.contains(rf"\b{INVALID}\b").any()
    # the statements over all cases count the valid ones only
    table = pd.read_csv(out / "sweep" / "results.csv", index_col=0)
    valid = table[(table["status"] == "ok") & table["valid"]]
    inside = int((valid["regime"] != "none").sum())
    if inside:
        assert f"of {inside} cases beyond a regime bound" in a.loc["regime_bounds", "hmpnm"]
    else:  # no valid case can test it: never "agree"
        assert a.loc["regime_bounds", "agrees"] == "not checked"


def test_a_case_whose_solver_did_not_converge_is_shown_as_such_never_as_an_outcome(
    patched_report,
):
    out, _ = patched_report
    md = (out / "report.md").read_text()
    failed = md.split("## Failed: no result")[1].split("\n## ")[0]
    assert f"- {FAILS}: MechanicsDidNotConverge: at event 25: {NO_ANSWER}" in failed
    outside = md.split("## 7. Outside the model's validity")[1].split("\n## ")[0]
    assert f"- {FAILS}:" not in outside  # no result is not a result outside validity
    results = md.split("## Results table")[1]
    assert f"| {FAILS} |" not in results  # and no row of outcomes
    a = pd.read_csv(out / "agreement.csv").set_index("key")
    assert a.loc["s46_s35", "agrees"] == "not checked"
    assert a.loc["s46_s35", "hmpnm"] == (
        f"{FAILS} has no result: its mechanics solver did not converge "
        f"(MechanicsDidNotConverge: at event 25: {NO_ANSWER})"
    )


def test_a_regime_statement_no_valid_case_can_test_is_not_checked_never_agree():
    from hmpnm.studies.statements import NotCheckable, statements

    (st,) = [s for s in statements() if s.key == "regime_bounds"]
    t = pd.DataFrame(
        {
            "regime": ["none", "none"],
            "deformed": [True, False],
            "Pc_over_Pfrac": [0.042, 0.01],
            "Pv_over_Pfrac": [0.002, 0.004],
        },
        index=["S1", "S2"],
    )
    with pytest.raises(NotCheckable, match=r"largest Pc/Pfrac is 0\.042"):
        st.check(t)
    t.loc["S2", "regime"] = "capillary"  # one valid case beyond a bound, not deformed
    ok, text = st.check(t)
    assert not ok and text.startswith("0 of 1 cases beyond a regime bound deformed")


MARKER = "Hypothesis, not measured here:"


def test_a_hypothesis_names_the_backend_and_the_networks_the_table_records():
    from hmpnm.studies.statements import statements

    (st,) = [s for s in statements() if s.key == "estar_deform"]  # the default text
    t = _synthetic_table(0)
    contact = st.explain(t.assign(backend="contact", seeds=5))
    assert "contact backend's quasi-static mechanics" in contact and "spring" not in contact
    assert "mean and majority of 5 networks (seeds)" in contact and "seed 0" not in contact
    spring = st.explain(t.assign(backend="spring"))
    assert "spring model's pressure-only" in spring and "one network (seed 0)" in spring
    (sat,) = [s for s in statements() if s.key == "sigma_saturation"]
    assert "our contact pack" in sat.explain(t.assign(backend="contact"))


def _synthetic_table(seed: int, scale: float = 1.0) -> pd.DataFrame:
    from hmpnm.case import paper_ids

    rng = np.random.default_rng(seed)
    ids = paper_ids()
    n = len(ids)
    return pd.DataFrame(
        {
            "saturation_at_breakthrough": scale * rng.uniform(0.2, 0.7, n),
            "max_displacement_m": scale * rng.uniform(1e-5, 1e-3, n),
            "P_max_Pa": scale * rng.uniform(10, 1e5, n),
            "Ca": scale * rng.uniform(1e-8, 1e-2, n),
            "M": rng.choice([0.1, 10.0], n),
            "deformed": rng.random(n) < 0.5,
            "fractured": False,
            "overlap_beyond_radius": rng.random(n) < 0.5,
            "regime": rng.choice(["none", "capillary", "viscous"], n),
            "deformation_threshold_m": 2e-4,
        },
        index=pd.Index(ids, name="case_id"),
    )


def _clauses(text: str) -> list[str]:
    return [c for c in re.split(r"(?<=[.;])\s+", text.strip()) if c]


@pytest.mark.parametrize("seed", range(6))
def test_explanations_quote_the_table_or_say_they_are_hypotheses(seed):
    """Every clause an explanation states before its hypothesis quotes a number of the
    table (it changes when the table's numbers do); a cause nobody measured comes after
    the marker."""
    from hmpnm.studies.statements import statements

    t, t2 = _synthetic_table(seed), _synthetic_table(seed, scale=1.3)
    for st in statements():
        text = st.explain(t)
        assert len(text) > 20, st.key
        measured, _, hypothesis = text.partition(MARKER)
        other = st.explain(t2).partition(MARKER)[0]
        if not measured.strip():
            assert text.startswith(MARKER) and hypothesis.strip(), st.key
            continue
        mine, theirs = _clauses(measured), _clauses(other)
        assert len(mine) == len(theirs), (st.key, mine, theirs)
        for a, b in zip(mine, theirs, strict=True):
            assert a != b, f"{st.key}: '{a}' quotes no number of the table"


def test_seed_ensemble_gives_verdicts_as_k_of_n_seeds(tmp_path):
    from hmpnm.jobs.rows import load_rows
    from hmpnm.studies.reproduce import reproduce

    out = tmp_path / "rep"
    info = reproduce(out, n=6, seeds=[0, 1], workers=2, beside=None)
    assert info["failed"] == 0
    rows = pd.DataFrame(load_rows(out / "sweep")).T
    assert len(rows) == 100  # 50 cases × 2 seeds
    u = rows.set_index(rows.index)["max_displacement_m"].astype(float)
    report = (out / "report.md").read_text()
    assert "each on seeds 0, 1" in report and "k of 2 seeds" in report
    table = pd.read_csv(out / "figures" / "regime_map.csv", index_col=0)
    for cid in ("S3", "S17"):
        pair = u[[f"{cid}-s0", f"{cid}-s1"]]
        assert table.loc[cid, "max_displacement_m"] == pytest.approx(pair.mean(), rel=1e-12)
    # the counts come from the seeds' own verdicts
    deformed = rows["deformed"].astype(bool)
    k = int(deformed[["S17-s0", "S17-s1"]].sum())
    assert "| S17 |" in report
    line = next(x for x in report.splitlines() if x.startswith("| S17 |"))
    assert line.rstrip(" |").split("|")[-2].strip() == str(k)


def test_beside_verdicts_read_flags_from_csv_text_and_nan():
    """Rows read back from results.csv carry "True"/"False" text or NaN for flags
    older rows lack: each is read as the flag it spells (bool("False") would say
    deformed), a missing `valid` as valid, a missing `unstable` as stable."""
    from hmpnm.studies.beside import verdict

    row = {"status": "ok", "deformed": "False", "fractured": "True", "valid": "True"}
    assert verdict(row) == "not deformed, fractured"
    row = {"status": "ok", "deformed": True, "unstable": float("nan"), "valid": float("nan")}
    assert verdict(row) == "deformed"
    row = {"status": "ok", "deformed": "True", "unstable": "True", "valid": "False"}
    assert verdict(row) == "deformed, unstable, outside validity"
    assert verdict({"status": "failed"}) == "failed"


def test_regime_map_draws_a_case_outside_validity_as_no_answer():
    # S8 outside validity (it deformed, but a grain moved a diameter): a grey cross,
    # in neither the deformed nor the undeformed markers (once drawn as deformed).
    import numpy as np
    import pandas as pd

    from hmpnm.io import figures as figs

    sims = pd.DataFrame(
        {"Pc_over_Pfrac": [1e-3, 2e-3, 3e-3], "Pv_over_Pfrac": [1e-4, 2e-2, 1e-5]},
        index=["S17", "S8", "S3"],
    )
    outcomes = {
        "S17": {"deformed": True, "valid": True},
        "S8": {"deformed": True, "valid": False},
        "S3": {"deformed": False, "valid": True},
    }
    ax = figs.regime_map(sims, None, outcomes=outcomes).axes[0]
    drawn = {c.get_label(): c.get_offsets() for c in ax.collections if c.get_label()[0] != "_"}
    assert np.allclose(drawn["simulation: deformed"], [[1e-3, 1e-4]])
    assert np.allclose(drawn["simulation: not deformed"], [[3e-3, 1e-5]])
    assert np.allclose(drawn["simulation outside the model's validity"], [[2e-3, 2e-2]])


def test_a_power_law_with_fewer_than_two_points_is_no_fit_not_a_traceback():
    from hmpnm.studies.reproduce import power_law_fit

    assert all(np.isnan(v) for v in power_law_fit(np.array([]), np.array([])))
    assert all(np.isnan(v) for v in power_law_fit(np.array([1e-3]), np.array([0.1])))
    c, k, r2 = power_law_fit(np.array([1e-3, 1e-2]), np.array([0.1, 1.0]))
    assert r2 == pytest.approx(1.0, abs=1e-12)
    assert k == pytest.approx(1.0, rel=1e-12) and c == pytest.approx(100.0, rel=1e-12)


@pytest.mark.slow
def test_reproduce_where_no_grain_moves_reports_no_fit_in_one_line(tmp_path, cli):
    """Rigid grains at n = 2: no valid case moved a grain, so there is no power law
    to fit; the report says so (it was a traceback in np.polyfit), nothing on stderr."""
    res = cli("reproduce", "--n", "2", "--backend", "rigid", "--out", str(tmp_path / "rp"))
    assert res.returncode == 0 and res.stderr == "", res.stderr
    assert "no power law (fewer than two valid cases moved a grain)" in res.stdout
    assert "No power law fitted" in (tmp_path / "rp" / "report.md").read_text()
