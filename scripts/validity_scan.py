"""The paper's S1–S50 on the default (spring) backend at n = 50, with the measures
behind the validity limits of hmpnm.physics.validity; writes
docs/data/validity_S1-S50.csv and prints it (docs/stability.md quotes it)."""

from __future__ import annotations

import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pandas as pd

OUT = Path(__file__).resolve().parent.parent / "docs" / "data" / "validity_S1-S50.csv"


def one(cid: str) -> dict:
    import hmpnm
    from hmpnm.physics.validity import DEFAULT_LIMITS, oscillations

    r = hmpnm.run(hmpnm.paper(cid))
    s = r.summary
    a = r.case.grains.radius_m
    side = r.network.n * r.network.spacing
    return {
        "case": cid,
        "max_overlap_over_radius": s["max_overlap_over_radius"],
        "max_u_over_domain": s["max_displacement_m"] / side,
        "max_u_over_diameter": s["max_displacement_m"] / (2 * a),
        "fractured": s["fractured"],
        "inlet_swings": oscillations(
            r.history["inlet_pressure_Pa"], DEFAULT_LIMITS.oscillation_factor
        ),
        "valid": s["valid"],
        "reasons": "; ".join(s["validity_reasons"]),
    }


if __name__ == "__main__":
    ids = [f"S{i}" for i in range(1, 51)]
    with ProcessPoolExecutor(int(sys.argv[1]) if len(sys.argv) > 1 else 2) as pool:
        table = pd.DataFrame(list(pool.map(one, ids))).set_index("case")
    OUT.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(OUT, float_format="%.4g")
    with pd.option_context("display.width", 200, "display.max_colwidth", 80):
        print(table.to_string(float_format=lambda v: f"{v:.3g}"))
    print(f"invalid: {', '.join(table.index[~table['valid']])}")
