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
    assert set(a["agrees"]) <= {"agree", "disagree"}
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
    assert f"{int(table['deformed'].sum())} deformed" in md
