"""Where deformation starts on the pressure-ratio map, per pack and backend: the
paper's open question (its regime bounds sit one to three orders below 1, §4).

From a sweep's table (one row per case, or per case over seeds): for each ratio
(Pc/Pfrac, Pv/Pfrac and the measured P_max/Pfrac) the smallest value among the
valid deformed cases and the largest among the valid undeformed ones; the
ratio separates the two cleanly when the first exceeds the second. A case that
failed (a solver that did not converge) has no result: counted apart, in no bound.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

#: The ratios a bound is read on: column name → label.
RATIOS = {
    "Pc_over_Pfrac": "Pc/Pfrac",
    "Pv_over_Pfrac": "Pv/Pfrac",
    "Pmax_over_Pfrac": "P_max/Pfrac",
}


def with_measured_ratio(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with the column Pmax_over_Pfrac = P_max_Pa / Pfrac_Pa."""
    t = table.copy()
    t["Pmax_over_Pfrac"] = pd.to_numeric(t["P_max_Pa"]) / pd.to_numeric(t["Pfrac_Pa"])
    return t


def bounds(table: pd.DataFrame) -> dict[str, float | int | bool]:
    """The regime bounds of one sweep: per ratio, ``<r>_min_deformed``,
    ``<r>_max_undeformed`` and ``<r>_separates``; the counts of valid deformed,
    valid undeformed and outside-validity cases, and of the failed ones (an error, a
    solver that did not converge: no result, in no bound)."""
    ran = table["status"] == "ok"
    t = with_measured_ratio(table[ran])
    valid = t["valid"].astype(bool)
    deformed = t["deformed"].astype(bool)
    yes, no = t[valid & deformed], t[valid & ~deformed]
    out: dict[str, float | int | bool] = {
        "valid_deformed": len(yes),
        "valid_undeformed": len(no),
        "outside_validity": int((~valid).sum()),
        "failed": int((~ran).sum()),
    }
    for col in RATIOS:
        lo = float(pd.to_numeric(yes[col]).min()) if len(yes) else np.nan
        hi = float(pd.to_numeric(no[col]).max()) if len(no) else np.nan
        out[f"{col}_min_deformed"] = lo
        out[f"{col}_max_undeformed"] = hi
        out[f"{col}_separates"] = bool(len(yes) and len(no) and lo > hi)
    return out


def bounds_table(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """One row of :func:`bounds` per labelled sweep ("square/spring", …)."""
    return pd.DataFrame({label: bounds(t) for label, t in tables.items()}).T.rename_axis(
        "configuration"
    )
