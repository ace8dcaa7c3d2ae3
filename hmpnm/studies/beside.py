"""Two mechanics backends' verdicts beside the paper's, case by case.

The reproduction report's section "Spring and contact beside the paper": for every
paper case the regime its bounds give, the verdict the paper states where it states
one (:data:`.statements.PAPER_VERDICTS`), and each backend's verdict and max |u|;
then how often each backend agrees with the paper's stated verdicts and with the
other backend, and the paper's statements checked on each backend's results."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd

from .markdown import md_table, phrase_every
from .statements import PAPER_VERDICTS, NotCheckable, statements


def verdict(row: Mapping) -> str:
    """One run's verdict in words: "deformed" / "not deformed", then "fractured",
    "unstable" or "outside validity" where they hold; "failed" if it did not run."""
    if str(row.get("status", "ok")) != "ok":
        return "failed"
    words = ["deformed" if _flag(row["deformed"]) else "not deformed"]
    if _flag(row.get("fractured")):
        words.append("fractured")
    if _flag(row.get("unstable")):
        words.append("unstable")
    if not _flag(row.get("valid", True), default=True):
        words.append("outside validity")
    return ", ".join(words)


def _flag(value: object, default: bool = False) -> bool:
    if value is None or (isinstance(value, float) and value != value):  # missing / NaN
        return default
    if isinstance(value, str):
        return value.strip().lower() == "true"
    return bool(value)


def _answer(row: Mapping) -> bool | None:
    """The run's deformed verdict if it is an answer (ran, within validity), else None."""
    if str(row.get("status", "ok")) != "ok" or not _flag(row.get("valid", True), default=True):
        return None
    return _flag(row["deformed"])


def verdict_table(tables: Mapping[str, pd.DataFrame], ids: Sequence[str]) -> pd.DataFrame:
    """One row per case of ``ids``: ``regime`` (from the first table), ``paper``
    (the stated verdict or ""), and for each backend ``NAME`` (its verdict) and
    ``NAME max |u| (mm)``; ``tables`` maps backend name to a results table indexed
    by case id."""
    first = next(iter(tables.values()))
    rows = []
    for cid in ids:
        row: dict[str, object] = {"case": cid}
        row["regime"] = first.loc[cid, "regime"] if cid in first.index else ""
        stated = PAPER_VERDICTS.get(cid)
        row["paper"] = "" if stated is None else ("deformed" if stated[0] else "not deformed")
        for name, t in tables.items():
            r = t.loc[cid].to_dict() if cid in t.index else {"status": "failed"}
            row[name] = verdict(r)
            u = r.get("max_displacement_m")
            row[f"{name} max |u| (mm)"] = 1e3 * float(u) if r.get("status") == "ok" else None
        rows.append(row)
    return pd.DataFrame(rows).set_index("case")


def agreement_counts(tables: Mapping[str, pd.DataFrame], ids: Sequence[str]) -> dict[str, str]:
    """In words, per backend: its deformed verdicts against the paper's stated ones,
    and (key "between") the backends' deformed verdicts against each other, counted
    over the cases where both are answers."""
    out = {}
    for name, t in tables.items():
        hits = total = 0
        none = []
        for cid, (stated, _) in PAPER_VERDICTS.items():
            ans = _answer(t.loc[cid].to_dict()) if cid in t.index else None
            if ans is None:
                none.append(cid)
                continue
            total += 1
            hits += ans == stated
        txt = f"{hits} of {total} of the paper's stated verdicts"
        out[name] = txt + (f" ({', '.join(none)} not an answer)" if none else "")
    names = list(tables)
    if len(names) == 2:
        a, b = (tables[k] for k in names)
        same = both = 0
        for cid in ids:
            va = _answer(a.loc[cid].to_dict()) if cid in a.index else None
            vb = _answer(b.loc[cid].to_dict()) if cid in b.index else None
            if va is None or vb is None:
                continue
            both += 1
            same += va == vb
        out["between"] = f"{same} of {both} cases where both are answers"
    return out


def statement_columns(tables: Mapping[str, pd.DataFrame]) -> pd.DataFrame:
    """The paper's statements (index: key) checked on each backend's valid rows:
    "agree", "disagree" or "not checked" (a case it needs is failed or invalid)."""
    cols: dict[str, dict[str, str]] = {}
    for name, t in tables.items():
        ok = t[(t["status"] == "ok") & t["valid"].map(lambda v: _flag(v, default=True))].copy()
        ok["deformed"] = ok["deformed"].map(_flag)
        col = {}
        for st in statements():
            try:
                col[st.key] = "agree" if st.check(ok)[0] else "disagree"
            except (KeyError, NotCheckable):
                col[st.key] = "not checked"
        cols[name] = col
    out = pd.DataFrame(cols)
    out.insert(0, "statement", [st.paper for st in statements()])
    out.insert(0, "where", [st.where for st in statements()])
    out.index.name = "key"
    return out


def section(
    out: Path,
    table: pd.DataFrame,
    backend: str,
    beside: tuple[str, pd.DataFrame, int, float],
    written: dict[str, Path],
) -> list[str]:
    """The report's section 8: the study's (``backend``, "the spring backend") and a
    second backend's verdicts beside the paper's; writes its CSVs into ``out``."""
    name2, t2, every2, seconds = beside
    name1 = backend.removeprefix("the ").removesuffix(" backend")
    tables = {name1: table, name2: t2}
    ids = list(table.index) + [i for i in t2.index if i not in table.index]
    vt = verdict_table(tables, ids)
    vt.to_csv(out / "verdicts_beside.csv")
    written["verdicts_beside"] = out / "verdicts_beside.csv"
    sc = statement_columns(tables)
    sc.to_csv(out / "statements_beside.csv")
    counts = agreement_counts(tables, ids)
    return [
        "",
        f"## 8. {name1.capitalize()} and {name2} beside the paper",
        "",
        f"The same cases on the {name2} backend, mechanics solved "
        f"{phrase_every(every2)} (sweep {seconds:.1f} s). Deformed verdicts against the "
        f"paper's stated ones (§2.3, §3.2): {name1} {counts[name1]}; {name2} "
        f"{counts[name2]}. {name1.capitalize()} and {name2} agree in "
        f'{counts.get("between", "no case")}. A verdict with "outside validity" '
        '(for contact: "unstable", the pack lost stability or no equilibrium was found) '
        "is not an answer. "
        "Files: `verdicts_beside.csv`, `statements_beside.csv`.",
        "",
        "### The paper's statements on each backend",
        "",
        md_table(sc.set_index("where")),
        "",
        "### Case by case",
        "",
        md_table(vt),
    ]
