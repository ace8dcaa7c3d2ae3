"""`hmpnm validate`: every row measured against an outside reference, its verdict
following from the measured number and the stated tolerance."""

from __future__ import annotations

import pandas as pd
import pytest

from hmpnm.studies import validate as v


def test_closed_form_rows_pass_at_their_tolerance():
    # Hagen–Poiseuille (1e-9), Hertz in series (1e-8), volume conservation (1e-9).
    for row in (v.poiseuille_permeability(), v.hertz_two_contacts(), v.mass_balance()):
        assert row.status == "pass", row


def test_a_row_fails_when_its_measurement_misses_the_reference():
    # An IP cluster on a tiny lattice is far from 1.82: the row must say fail.
    row, data = v.fractal_dimension((9, 11), seeds=2, trapping=True)
    assert abs(data["d_inf"] - 1.82) > 0.05
    assert row.status == "fail"


def test_mass_dimension_of_a_filled_disc_is_two_and_of_a_line_one():
    import numpy as np

    g = np.stack(np.meshgrid(np.arange(-60, 61), np.arange(-60, 61)), -1).reshape(-1, 2)
    disc = g[np.hypot(*g.T) <= 60].astype(float)
    line = np.column_stack([np.arange(-60, 61), np.zeros(121)]).astype(float)
    assert v.mass_dimension(disc, np.zeros(2), 1.0, 121) == pytest.approx(2.0, abs=0.05)
    assert v.mass_dimension(line, np.zeros(2), 1.0, 121) == pytest.approx(1.0, abs=0.05)


def test_validate_quick_writes_report_csv_and_figures(tmp_path, cli):
    out = tmp_path / "val"
    res = cli("validate", "--quick", "--out", str(out), "--quiet", timeout=600)
    assert res.returncode == 0, res.stderr
    table = pd.read_csv(out / "validate.csv")
    assert set(table["status"]) <= {"pass", "fail", "not run"}
    assert len(table) == 17  # 14 + contact's convergence + a seed row per backend
    report = (out / "report.md").read_text()
    for check in table["check"]:
        assert check.replace("|", "\\|") in report  # escaped in the markdown table
    assert (out / "figures" / "lenormand.png").stat().st_size > 10_000
    assert (out / "figures" / "fractal_dimension.png").stat().st_size > 10_000
    assert "E8" in report  # the misprint is named
    volumes = pd.read_csv(out / "pore_volumes.csv")
    assert list(volumes["case"]) == ["S17", "S16"]
    assert (volumes["max_pore_volume_change"] > 0).all()  # the volumes did move
    assert "## Pore volumes that follow the grains" in report
