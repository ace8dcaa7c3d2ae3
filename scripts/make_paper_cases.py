"""Write data/cases/S*.toml from the paper's transcribed Tables 1–2.

Run once from the project root: ``python scripts/make_paper_cases.py``.
The inputs are the paper's (in its units); the common settings are the
paper's §2.2: a = 1 mm, λ = 0.3, n = 50, water defending (1 mPa·s).
"""

import csv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TEMPLATE = """\
# Paper case {case} (Tables 1-2). Units are stated in each key's suffix.
id = "{case}"
description = "Paper case {case}: gamma = {g} mN/m, mu_in = {mu} mPa.s, Q = {q} m3/s, E* = {e} kPa, sigma' = {s} kPa"

[fluids]
interfacial_tension_mN_per_m = {g}
invading_viscosity_mPa_s = {mu}
defending_viscosity_mPa_s = 1.0
contact_angle_deg = 0.0

[injection]
rate_m3_per_s = {q}

[grains]
radius_mm = 1.0
effective_modulus_kPa = {e}
confining_stress_kPa = {s}

[network]
n = 50
disorder = 0.3
seed = 0
domain = "quarter"
"""


def main() -> None:
    out = ROOT / "data" / "cases"
    out.mkdir(parents=True, exist_ok=True)
    with open(ROOT / "data" / "paper_simulation_cases.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            text = TEMPLATE.format(
                case=row["case"],
                g=float(row["gamma_mN_per_m"]),
                mu=float(row["mu_in_mPa_s"]),
                q=float(row["Q_m3_per_s"]),
                e=float(row["Estar_kPa"]),
                s=float(row["sigma_eff_kPa"]),
            )
            (out / f"{row['case']}.toml").write_text(text)


if __name__ == "__main__":
    main()
