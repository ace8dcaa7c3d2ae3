"""The paper's qualitative statements, each with a check against a sweep's results
table (indexed by case id) and, where ours differs, an explanation.

An explanation states as fact only what the table measured (and quotes its
numbers); a cause nobody measured here is worded as a hypothesis, after
:data:`HYPOTHESIS`."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import pandas as pd

#: How an explanation marks a cause the run did not measure.
HYPOTHESIS = "Hypothesis, not measured here:"


@dataclass
class Statement:
    """One qualitative statement of the paper, checked against our sweep."""

    key: str
    paper: str
    where: str
    check: Callable[[pd.DataFrame], tuple[bool, str]]
    explanation: str | Callable[[pd.DataFrame], str] = ""

    def explain(self, t: pd.DataFrame) -> str:
        """Why our result may differ: what ``t`` measured, with its numbers, then any
        cause not measured here as a hypothesis (after :data:`HYPOTHESIS`)."""
        text = self.explanation(t) if callable(self.explanation) else self.explanation
        return text or (
            f"{HYPOTHESIS} {_networks(t)}, a randomness that weighs more on a small "
            f"pack; and {MECHANICS.get(_backend(t), 'our mechanics')} differ from the "
            "paper's HM-PNM."
        )


#: Each backend's mechanics, as a hypothesis that blames it names it.
MECHANICS = {
    "spring": "the spring model's pressure-only, shear-free mechanics",
    "contact": "the contact backend's quasi-static mechanics (a Hertz–Mindlin pack "
    "solved for equilibrium at each coupling step, not integrated in time)",
}


def _backend(t: pd.DataFrame) -> str:
    """The one backend the rows of ``t`` record ("" where none or several)."""
    names = set(t["backend"].dropna().astype(str)) if "backend" in t else set()
    return names.pop() if len(names) == 1 else ""


def _networks(t: pd.DataFrame) -> str:
    """How many networks each case of ``t`` stands on: one, or the seeds it averages."""
    k = int(pd.to_numeric(t["seeds"]).max()) if "seeds" in t and len(t) else 1
    if k > 1:
        return f"each case is the mean and majority of {k} networks (seeds)"
    return "each case is one network (seed 0)"


def _ours(t: pd.DataFrame) -> str:
    """Our pack, named by the backend that moved it ("our spring pack")."""
    name = _backend(t)
    return f"our {name} pack" if name else "our pack"


def _u(t: pd.DataFrame, cid: str) -> float:
    return float(t.loc[cid, "max_displacement_m"])


def _sat(t: pd.DataFrame, cid: str) -> float:
    return float(t.loc[cid, "saturation_at_breakthrough"])


def _series(t: pd.DataFrame, ids: tuple[str, ...], col: str, fmt: str = "{:.3g}") -> str:
    return ", ".join(f"{i} {fmt.format(float(t.loc[i, col]))}" for i in ids)


def _monotone(t: pd.DataFrame, ids: tuple[str, ...], col: str, rising: bool) -> bool:
    v = [float(t.loc[i, col]) for i in ids]
    return all((b > a) if rising else (b < a) for a, b in itertools.pairwise(v))


def _trend(ids: tuple[str, ...], col: str, rising: bool, unit: str = "mm", scale: float = 1e3):
    def check(t: pd.DataFrame) -> tuple[bool, str]:
        txt = ", ".join(f"{i} {scale * float(t.loc[i, col]):.3g}" for i in ids)
        return _monotone(t, ids, col, rising), f"{txt} {unit}"

    return check


def _deformed(yes: tuple[str, ...], no: tuple[str, ...]):
    def check(t: pd.DataFrame) -> tuple[bool, str]:
        ok = all(bool(t.loc[i, "deformed"]) for i in yes) and not any(
            bool(t.loc[i, "deformed"]) for i in no
        )
        parts = [
            f"{i} {'deformed' if t.loc[i, 'deformed'] else 'not deformed'} "
            f"({1e3 * _u(t, i):.3g} mm)"
            for i in (*yes, *no)
        ]
        return ok, "; ".join(parts)

    return check


def _saturation_values(pairs: tuple[tuple[str, float], ...], tol: float):
    def check(t: pd.DataFrame) -> tuple[bool, str]:
        ok = all(abs(_sat(t, i) - v) <= tol for i, v in pairs)
        txt = "; ".join(f"{i} {100 * _sat(t, i):.1f} % (paper {100 * v:.1f} %)" for i, v in pairs)
        return ok, txt

    return check


class NotCheckable(Exception):
    """No valid case of the table can test the statement; the message says why."""


def _regime_check(t: pd.DataFrame) -> tuple[bool, str]:
    inside = t["regime"] != "none"
    if not inside.any():  # "0 of 0 deformed" would read as agreement
        largest = "; ".join(
            f"the largest {col.replace('_over_', '/')} is {float(t[col].max()):.3g}"
            for col in ("Pc_over_Pfrac", "Pv_over_Pfrac")
            if col in t and len(t)
        )
        raise NotCheckable(
            f"no valid case lies beyond either regime bound{'; ' + largest if largest else ''}"
        )
    deformed = t["deformed"].astype(bool)
    hits = int((inside & deformed).sum())
    miss = int((inside & ~deformed).sum())
    extra = int((~inside & deformed).sum())
    ok = miss == 0
    return ok, (
        f"{hits} of {int(inside.sum())} cases beyond a regime bound deformed; "
        f"{extra} more deformed in the transition zone ({', '.join(t.index[~inside & deformed])})"
    )


def _pattern_check(t: pd.DataFrame) -> tuple[bool, str]:
    low = t.loc[t["M"] < 1, "saturation_at_breakthrough"].median()
    high = t.loc[t["M"] > 1, "saturation_at_breakthrough"].median()
    return bool(
        low < high
    ), f"median saturation {100 * low:.0f} % (M < 1) vs {100 * high:.0f} % (M > 1)"


def _explain_q_saturation(t: pd.DataFrame) -> str:
    s7, s22, s3, s8 = (_sat(t, i) for i in ("S7", "S22", "S3", "S8"))
    parts = []
    if not (s7 > s22 > s3):
        parts.append(
            f"Ours does not fall from S7 through S22 to S3: S7 {100 * s7:.0f} %, "
            f"S22 {100 * s22:.0f} %, S3 {100 * s3:.0f} %."
        )
    if bool(t.loc["S8", "overlap_beyond_radius"]):
        parts.append(
            f"At S8 the inlet pressure reaches {t.loc['S8', 'P_max_Pa']:.3g} Pa and the Hertz "
            "overlaps pass a grain radius (outside the contact law's validity); S8's "
            f"saturation at breakthrough is {100 * s8:.0f} % against the paper's ~30 %."
        )
    if not parts:
        return ""
    causes = []
    if not (s7 > s22 > s3):
        causes.append(
            "a faster stable front sweeps more, as on the classical Ca–M diagram, while the "
            "paper's opposite trend comes from grains pushed towards the boundaries widening "
            f"the central throats, a widening {_ours(t)} keeps small at these rates"
        )
    if bool(t.loc["S8", "overlap_beyond_radius"]):
        causes.append("at S8 the overlapping pack opens a channel the fluid follows")
    return " ".join(parts) + f" {HYPOTHESIS} " + "; ".join(causes) + "."


def _explain_sigma_saturation(t: pd.DataFrame) -> str:
    s16, s11 = _sat(t, "S16"), _sat(t, "S11")
    if s16 < s11:
        return (
            f"The direction agrees (S16 {100 * s16:.1f} % below S11 {100 * s11:.1f} %); the drop "
            f"is {100 * (s11 - s16):.1f} points against the paper's 21.3. {HYPOTHESIS} the "
            f"throats {_ours(t)} widens at σ' = 0.25 kPa divert less of the front into "
            "channels."
        )
    return (
        f"Ours does not fall: S16 {100 * s16:.1f} % against S11 {100 * s11:.1f} %. "
        f"{HYPOTHESIS} the throats {_ours(t)} widens do not channel the front here."
    )


def _explain_s46(t: pd.DataFrame) -> str:
    return (
        f"S46's capillary number is {float(t.loc['S46', 'Ca']):.2g} and its largest inlet "
        f"pressure {t.loc['S46', 'P_max_Pa']:.3g} Pa against σ' = 25 kPa; it moves no grain "
        f"more than {1e3 * _u(t, 'S46'):.3g} mm. {HYPOTHESIS} the paper's deformation there "
        "needs forces our coupling does not have — in hmpnm the fluid acts on the grains "
        "only through pore pressures, not, for instance, through interfacial forces on the "
        "grains."
    )


def statements() -> list[Statement]:
    """The paper's qualitative statements, each with the check of our result."""
    return [
        Statement(
            "mu_saturation",
            "Higher invading viscosity raises the saturation at "
            "percolation (fingering at M < 1, stable at M > 1)",
            "§2.3.1, Fig. 2a",
            lambda t: (
                _monotone(t, ("S1", "S2", "S3"), "saturation_at_breakthrough", True),
                _series(t, ("S1", "S2", "S3"), "saturation_at_breakthrough"),
            ),
        ),
        Statement(
            "mu_deform",
            "Case S3 (μ_in = 28 mPa·s) deforms; deformation grows with μ_in",
            "§2.3.1",
            lambda t: (
                bool(t.loc["S3", "deformed"])
                and _monotone(t, ("S1", "S2", "S3"), "max_displacement_m", True),
                _trend(("S1", "S2", "S3"), "max_displacement_m", True)(t)[1],
            ),
        ),
        Statement(
            "q_deform_m_gt_1",
            "Deformation grows with the flow rate at M > 1",
            "§2.3.2, Fig. 2b",
            _trend(("S7", "S22", "S3", "S8"), "max_displacement_m", True),
        ),
        Statement(
            "q_deform_m_lt_1",
            "Deformation grows with the flow rate at M < 1",
            "§2.3.2",
            _trend(("S4", "S5", "S6"), "max_displacement_m", True),
        ),
        Statement(
            "q_saturation",
            "At M > 1 the saturation at percolation falls with the flow "
            "rate, from ~70 % (Q = 1e-8 m³/s) to ~30 % (Q = 1e-4 m³/s)",
            "§2.3.2",
            lambda t: (
                _monotone(t, ("S7", "S22", "S3", "S8"), "saturation_at_breakthrough", False)
                and abs(_sat(t, "S7") - 0.7) < 0.1
                and abs(_sat(t, "S8") - 0.3) < 0.1,
                _series(t, ("S7", "S22", "S3", "S8"), "saturation_at_breakthrough"),
            ),
            _explain_q_saturation,
        ),
        Statement(
            "gamma_deform",
            "Deformation grows with the interfacial tension",
            "§2.3.3, Fig. 2c",
            lambda t: (
                _monotone(t, ("S3", "S11", "S12"), "max_displacement_m", True)
                and _monotone(t, ("S1", "S9", "S10"), "max_displacement_m", True),
                _trend(("S3", "S11", "S12"), "max_displacement_m", True)(t)[1]
                + "; "
                + _trend(("S1", "S9", "S10"), "max_displacement_m", True)(t)[1],
            ),
        ),
        Statement(
            "estar_deform",
            "Stiffer grains deform less: E* = 500 kPa deforms, "
            "50 MPa shows no or minimal deformation",
            "§2.3.4, Fig. 2d",
            lambda t: (
                _monotone(t, ("S11", "S20", "S21"), "max_displacement_m", False)
                and bool(t.loc["S11", "deformed"])
                and not bool(t.loc["S21", "deformed"]),
                _trend(("S11", "S20", "S21"), "max_displacement_m", False)(t)[1],
            ),
        ),
        Statement(
            "sigma_deform",
            "A higher effective confining stress reduces deformation",
            "§2.3.5, Fig. 2e",
            _trend(("S16", "S17", "S11", "S36"), "max_displacement_m", False),
        ),
        Statement(
            "sigma_saturation",
            "Low confinement lowers the saturation at percolation: "
            "45.2 % at S16 (σ' = 0.25 kPa) against 66.5 % at S11 (σ' = 25 kPa)",
            "§2.3.5",
            lambda t: (
                _sat(t, "S16") < _sat(t, "S11")
                and _saturation_values((("S16", 0.452), ("S11", 0.665)), 0.05)(t)[0],
                _saturation_values((("S16", 0.452), ("S11", 0.665)), 0.05)(t)[1],
            ),
            _explain_sigma_saturation,
        ),
        Statement(
            "s17_s48",
            "S17 deforms, S48 does not, although S48 has the larger force ratios",
            "§3.2, Fig. 4",
            _deformed(("S17",), ("S48",)),
        ),
        Statement(
            "s46_s35",
            "S46 deforms, S35 does not",
            "§3.2, Fig. 4",
            _deformed(("S46",), ("S35",)),
            _explain_s46,
        ),
        Statement(
            "regime_bounds",
            "Deformation occurs beyond Pc/Pfrac ≈ 0.1 (capillary) or "
            "Pv/Pfrac ≈ 0.01 (drag), with a transition from Pc/Pfrac ≈ 1e-3",
            "§3.4, Fig. 6",
            _regime_check,
        ),
        Statement(
            "flow_pattern",
            "M < 1 gives fingering (low saturation), M > 1 stable displacement",
            "§3.1, Fig. 3",
            _pattern_check,
        ),
    ]


#: The verdicts the paper states case by case (deformed or not), with where it says so.
PAPER_VERDICTS: dict[str, tuple[bool, str]] = {
    "S3": (True, "§2.3.1"),
    "S11": (True, "§2.3.4"),
    "S21": (False, "§2.3.4"),
    "S17": (True, "§3.2"),
    "S48": (False, "§3.2"),
    "S46": (True, "§3.2"),
    "S35": (False, "§3.2"),
}
