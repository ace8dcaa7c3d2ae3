"""Dimensionless numbers of a case (MODEL.md §8) and the deformation regimes.

Pure functions of SI quantities; :func:`numbers` and :func:`table` evaluate
them for whole cases.  The paper's Tables 1–2 are reproduced with
``stiffness="grain"`` (E = 2E*) in the fracture pressure.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Literal

from .contact import confining_contact_force, initial_contraction

if TYPE_CHECKING:  # pandas is imported only where a table is built
    import pandas as pd

    from ..case import Case

Stiffness = Literal["grain", "medium"]
STIFFNESS_CONVENTIONS: dict[str, str] = {
    "grain": "E = 2E* (grain modulus with ν = 0; reproduces the paper's tables)",
    "medium": "E = E*·√(h0/(2a)) (the paper's medium stiffness K/(2a))",
}

#: Default regime bounds of the pressure-ratio map (paper §3.4).
CAPILLARY_BOUND = 1e-1
CAPILLARY_TRANSITION = 1e-3
DRAG_BOUND = 1e-2
REGIMES = ("none", "capillary-induced", "drag-driven", "mixed")


def seepage_velocity(rate: float, radius: float) -> float:
    """V = Q / (π a²), m/s."""
    return rate / (math.pi * radius**2)


def viscous_force(viscosity: float, radius: float, velocity: float) -> float:
    """Stokes seepage force Fv = 6π μ a V, N."""
    return 6.0 * math.pi * viscosity * radius * velocity


def capillary_force(interfacial_tension: float, radius: float) -> float:
    """Fc = π a γ, N."""
    return math.pi * radius * interfacial_tension


def skeletal_force(radius: float, confining_stress: float) -> float:
    """Fsk = 4 a² σ', N."""
    return confining_contact_force(radius, confining_stress)


def capillary_pressure(interfacial_tension: float, radius: float) -> float:
    """Pc = 2γ / r̄ with r̄ = a/2, i.e. 4γ/a, Pa."""
    return 2.0 * interfacial_tension / (radius / 2.0)


def viscous_pressure(viscosity: float, velocity: float, radius: float) -> float:
    """Viscous drag pressure Pv = 6 μ V / a, Pa."""
    return 6.0 * viscosity * velocity / radius


def medium_stiffness(effective_modulus: float, contraction: float, radius: float) -> float:
    """The paper's medium stiffness E = K/(2a) = E*·√(h/(2a)), Pa."""
    return effective_modulus * math.sqrt(contraction / (2.0 * radius))


def stiffness(
    effective_modulus: float, radius: float, confining_stress: float, convention: Stiffness
) -> float:
    """The modulus E used in Pfrac, τ1 and P_max/E under a named convention, Pa."""
    if convention == "grain":
        return 2.0 * effective_modulus
    if convention == "medium":
        h0 = initial_contraction(radius, effective_modulus, confining_stress)
        return medium_stiffness(effective_modulus, h0, radius)
    raise ValueError(f"stiffness convention {convention!r}: must be one of 'grain', 'medium'")


def fracture_pressure(
    interfacial_tension: float, modulus: float, radius: float, confining_stress: float
) -> float:
    """Pfrac = √(γ E / l) + abs(σ') with crack length l = 2a, Pa."""
    return math.sqrt(interfacial_tension * modulus / (2.0 * radius)) + abs(confining_stress)


def capillary_number(viscosity: float, velocity: float, interfacial_tension: float) -> float:
    """Ca = μ_in V / γ."""
    return viscosity * velocity / interfacial_tension


def modified_capillary_number(ca: float, n: int, disorder: float) -> float:
    """Holtzman & Juanes' Ca* = Ca · (L/2a) · (1−λ²)/λ with L = 2a·n (inf for λ = 0)."""
    if disorder == 0:
        return math.inf
    return ca * n * (1.0 - disorder**2) / disorder


def fracturing_number(
    interfacial_tension: float,
    disorder: float,
    effective_modulus: float,
    radius: float,
    contraction: float,
) -> float:
    """Nf = √(2γ) / (λ E* (a h0)^½), as printed in the paper.

    As printed it is not dimensionless: its unit is (N/m)^½ / (Pa·m) = (m/N)^½, so its
    value depends on the unit system; hmpnm evaluates it in SI (inf for λ = 0).
    """
    if disorder == 0:
        return math.inf
    return math.sqrt(2.0 * interfacial_tension) / (
        disorder * effective_modulus * math.sqrt(radius * contraction)
    )


def tau1(
    viscosity: float, radius: float, velocity: float, modulus: float, permeability: float
) -> float:
    """Huang et al.'s τ1 = t_d / t_i = μ l V / (E k), l = 2a."""
    return viscosity * 2.0 * radius * velocity / (modulus * permeability)


def classify_regime(
    pc_ratio: float,
    pv_ratio: float,
    capillary_bound: float = CAPILLARY_BOUND,
    drag_bound: float = DRAG_BOUND,
) -> str:
    """Deformation regime on the Pc/Pfrac – Pv/Pfrac map.

    'capillary-induced' when Pc/Pfrac ≥ capillary_bound, 'drag-driven' when
    Pv/Pfrac ≥ drag_bound, 'mixed' when both, 'none' otherwise.
    """
    cap = pc_ratio >= capillary_bound
    drag = pv_ratio >= drag_bound
    if cap and drag:
        return "mixed"
    if cap:
        return "capillary-induced"
    if drag:
        return "drag-driven"
    return "none"


def numbers(
    case: Case,
    permeability: float | None = None,
    stiffness_convention: Stiffness = "grain",
) -> dict[str, float | str]:
    """Every number of MODEL.md §8 for one case (τ1 only when k is given, m²), with
    a the mean grain radius of the case's pack (grains.radius_m on equal grains)."""
    f, g, inj = case.fluids, case.grains, case.injection
    a = g.radius_m * case.network.mean_radius_fraction
    mu = f.invading_viscosity_Pa_s
    gamma = f.interfacial_tension_N_per_m
    v = seepage_velocity(inj.rate_m3_per_s, a)
    h0 = initial_contraction(a, g.effective_modulus_Pa, g.confining_stress_Pa)
    e_mod = stiffness(g.effective_modulus_Pa, a, g.confining_stress_Pa, stiffness_convention)
    fsk = skeletal_force(a, g.confining_stress_Pa)
    pfrac = fracture_pressure(gamma, e_mod, a, g.confining_stress_Pa)
    pc = capillary_pressure(gamma, a)
    pv = viscous_pressure(mu, v, a)
    ca = capillary_number(mu, v, gamma)
    out: dict[str, float | str] = {
        "V_m_per_s": v,
        "h0_m": h0,
        "E_Pa": e_mod,
        "Fv_N": viscous_force(mu, a, v),
        "Fc_N": capillary_force(gamma, a),
        "Fsk_N": fsk,
        "Pc_Pa": pc,
        "Pv_Pa": pv,
        "Pfrac_Pa": pfrac,
        "Fv_over_Fsk": viscous_force(mu, a, v) / fsk,
        "Fc_over_Fsk": capillary_force(gamma, a) / fsk,
        "Pc_over_Pfrac": pc / pfrac,
        "Pv_over_Pfrac": pv / pfrac,
        "Ca": ca,
        "M": f.mobility_ratio,
        "Ca_star": modified_capillary_number(ca, case.network.n, case.network.disorder),
        "Nf": fracturing_number(gamma, case.network.disorder, g.effective_modulus_Pa, a, h0),
        "tau1": math.nan,
        "regime": classify_regime(pc / pfrac, pv / pfrac),
    }
    if permeability is not None:
        out["tau1"] = tau1(mu, a, v, e_mod, permeability)
    return out


def table(
    cases: Iterable[Case],
    permeabilities: dict[str, float] | None = None,
    stiffness_convention: Stiffness = "grain",
) -> pd.DataFrame:
    """The numbers of :func:`numbers` for many cases, one row per case id."""
    import pandas as pd

    rows = []
    for case in cases:
        k = (permeabilities or {}).get(case.case_id)
        rows.append({"case": case.case_id, **numbers(case, k, stiffness_convention)})
    return pd.DataFrame(rows).set_index("case")


#: The ratios the paper prints in Tables 1–2.
PRINTED_RATIOS = ("Fv_over_Fsk", "Fc_over_Fsk", "Pc_over_Pfrac", "Pv_over_Pfrac")


def compare_with_reference(ours: pd.DataFrame, reference: pd.DataFrame) -> pd.DataFrame:
    """Our printed ratios beside the reference's, with the relative error of each.

    Columns ``<ratio>``, ``<ratio>_paper`` and ``<ratio>_rel_err`` for every
    ratio of :data:`PRINTED_RATIOS`; rows without a reference get NaN.
    """
    import pandas as pd

    ref = reference.reindex(ours.index)
    cols: dict[str, pd.Series] = {}
    for name in PRINTED_RATIOS:
        cols[name] = ours[name]
        cols[f"{name}_paper"] = ref[name] if name in ref else pd.Series(index=ours.index)
        cols[f"{name}_rel_err"] = (ours[name] / cols[f"{name}_paper"] - 1.0).abs()
    out = pd.DataFrame(cols)
    out["regime"] = ours["regime"]
    return out
