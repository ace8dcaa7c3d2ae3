"""The shipped cases: the paper's S1–S50 and its experiments E1–E8."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import CaseError
from .files import load_case
from .resources import data_path
from .schema import Case

if TYPE_CHECKING:
    import pandas as pd

_ID = re.compile(r"^S([1-9]|[1-4][0-9]|50)$")


def paper_ids() -> list[str]:
    """The ids of the paper's simulation cases, S1 … S50, in order."""
    return [f"S{i}" for i in range(1, 51)]


@cache
def _paper(case_id: str) -> Case:
    return load_case(data_path(f"cases/{case_id}.toml"))


def paper(case_id: str) -> Case:
    """The paper's case ``case_id`` (S1 … S50) with its common settings
    (a = 1 mm, λ = 0.3, n = 50, water defending, quarter domain, seed 0)."""
    key = case_id.strip().upper()
    if not _ID.match(key):
        raise CaseError(f"case id {case_id!r}: the paper's cases are S1 … S50")
    return _paper(key)


def resolve(spec: Case | str | Path) -> Case:
    """A case from a Case, a shipped id (``S17``) or a TOML file path."""
    if isinstance(spec, Case):
        return spec
    text = str(spec)
    if not text.strip():
        raise CaseError(f"case {text!r}: empty; name a shipped case id (S1 … S50) or a TOML file")
    if _ID.match(text.strip().upper()) and not Path(text).exists():
        return paper(text)
    if text.lower().endswith(".toml") or Path(text).exists():
        return load_case(text)
    raise CaseError(f"case {text!r}: neither a shipped case id (S1 … S50) nor a TOML file")


def paper_table() -> pd.DataFrame:
    """Tables 1–2 as printed: inputs (paper units) and the four printed ratios."""
    import pandas as pd

    return pd.read_csv(data_path("paper_simulation_cases.csv")).set_index("case")


def experiments() -> pd.DataFrame:
    """Table 3: the Hele-Shaw experiments E1–E8 with their printed ratios."""
    import pandas as pd

    return pd.read_csv(data_path("paper_experiment_cases.csv")).set_index("case")
