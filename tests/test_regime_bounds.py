"""The regime bounds read off a sweep table (hmpnm.studies.regime_bounds)."""

from __future__ import annotations

import pandas as pd
import pytest

from hmpnm.studies.regime_bounds import bounds, bounds_table


def _table():
    # case: Pc/Pfrac, Pv/Pfrac, P_max, Pfrac, deformed, valid, status
    rows = {
        "A": (0.010, 1e-4, 50.0, 100.0, True, True, "ok"),  # P_max/Pfrac 0.5
        "B": (0.002, 5e-3, 70.0, 100.0, True, True, "ok"),  # 0.7
        "C": (0.030, 1e-5, 40.0, 100.0, False, True, "ok"),  # 0.4
        "D": (0.001, 2e-3, 10.0, 100.0, False, True, "ok"),  # 0.1
        "E": (0.500, 0.900, 900.0, 100.0, True, False, "ok"),  # outside validity
        "F": (0.900, 0.900, 900.0, 100.0, False, True, "failed"),  # failed: left out
    }
    cols = ["Pc_over_Pfrac", "Pv_over_Pfrac", "P_max_Pa", "Pfrac_Pa", "deformed", "valid", "status"]
    return pd.DataFrame.from_dict(rows, orient="index", columns=cols)


def test_bounds_take_valid_cases_only_and_say_whether_a_ratio_separates():
    b = bounds(_table())
    assert (b["valid_deformed"], b["valid_undeformed"], b["outside_validity"]) == (2, 2, 1)
    assert b["failed"] == 1  # F: no result, counted apart, in no bound
    assert b["Pc_over_Pfrac_min_deformed"] == 0.002
    assert b["Pc_over_Pfrac_max_undeformed"] == 0.030
    assert b["Pc_over_Pfrac_separates"] is False
    assert b["Pv_over_Pfrac_min_deformed"] == 1e-4
    assert b["Pv_over_Pfrac_max_undeformed"] == 2e-3
    assert b["Pmax_over_Pfrac_min_deformed"] == pytest.approx(0.5, rel=1e-15)
    assert b["Pmax_over_Pfrac_max_undeformed"] == pytest.approx(0.4, rel=1e-15)
    assert b["Pmax_over_Pfrac_separates"] is True


def test_bounds_table_has_a_row_per_configuration():
    t = bounds_table({"square/spring": _table(), "random/contact": _table().iloc[:3]})
    assert list(t.index) == ["square/spring", "random/contact"]
    assert t.loc["random/contact", "valid_undeformed"] == 1
