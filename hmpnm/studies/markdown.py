"""Markdown pieces of the study reports: tables and phrases."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd


def mm_range(values: pd.Series) -> str:
    """A length column (m) as "x" or "x–y" in mm."""
    lo, hi = 1e3 * float(values.min()), 1e3 * float(values.max())
    return f"{lo:.3g}" if math.isclose(lo, hi) else f"{lo:.3g}–{hi:.3g}"


def md_table(df: pd.DataFrame, floatfmt: str = "{:.3g}") -> str:
    """``df`` as a markdown table (floats as ``floatfmt``, NaN blank)."""
    cols = [df.index.name or "", *map(str, df.columns)]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for idx, row in df.iterrows():
        cells = [str(idx)]
        for v in row:
            if isinstance(v, float | np.floating):
                cells.append("" if v != v else floatfmt.format(v))
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def phrase_every(k: int) -> str:
    """A coupling interval in words: "every filling event", "every 25 filling events"."""
    return "every filling event" if k == 1 else f"every {k} filling events"
