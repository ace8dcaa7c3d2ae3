"""contact against LIGGGHTS and YADE on packs beyond the lattice (MODEL.md §11–12).

Each case runs on the same pack on contact, LIGGGHTS and YADE (YADE with
``avoid_granular_ratcheting`` off — the shear increment §11 specifies, as
LIGGGHTS — and with YADE's default, on), the DEM relaxed to its converged
``[dem] unbalanced_tol`` (1e-5), every run coupled every 25 events without
refinement. Per engine: max |u| of each, contact's error against it, the
displacement-field RMSD as a percentage of the engine's max |u|, the verdicts.

    python benchmarks/bench_packs_mechanics.py [--packs hexagonal random] [--n 19]
        [--out docs/data/bench_packs_mechanics.csv]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from _common import write_rows
from _contact_common import EVERY, REFERENCE_TOL, _dem_case, _run, _verdicts

from hmpnm import physics
from hmpnm.case import paper
from hmpnm.errors import MechanicsDidNotConverge

CASES = {"random": ("S17", "S3", "S37", "S48"), "hexagonal": ("S17", "S3")}
ENGINES = (
    ("liggghts", None),
    ("yade", {"avoid_granular_ratcheting": False}),
    ("yade", {"avoid_granular_ratcheting": True}),
)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--packs", nargs="+", default=["random", "hexagonal"])
    ap.add_argument("--n", type=int, default=19, help="about (n + 1)² grains (19: ~400)")
    ap.add_argument("--pack-seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("docs/data/bench_packs_mechanics.csv"))
    a = ap.parse_args(argv)
    rows = []
    for pack in a.packs:
        for cid in CASES[pack]:
            case = paper(cid).replace(
                **{"network.pack": pack, "network.n": a.n, "network.pack_seed": a.pack_seed}
            )
            c = _run(case, "contact")
            sc = c["summary"]
            for engine, options in ENGINES:
                label = (
                    engine
                    if options is None
                    else (
                        f"{engine} ratcheting "
                        + ("on" if options["avoid_granular_ratcheting"] else "off")
                    )
                )
                row = {
                    "pack": pack, "case": cid, "n": a.n, "grains": sc["network"]["grains"],
                    "pack_seed": a.pack_seed, "dem": label, "coupling_every": EVERY,
                    "dem_tol": REFERENCE_TOL[engine],
                    "contact_max_u_mm": 1e3 * sc["max_displacement_m"],
                    "contact_verdicts": _verdicts(sc), "contact_valid": sc["valid"],
                }  # fmt: skip
                try:
                    d = _run(_dem_case(case, REFERENCE_TOL[engine]), engine, options=options)
                except MechanicsDidNotConverge as e:
                    row["dem_verdicts"] = f"error: {e}"[:160]
                    rows.append(row)
                    print(row, flush=True)
                    continue
                sd = d["summary"]
                m_d = sd["max_displacement_m"]
                row.update(
                    dem_max_u_mm=1e3 * m_d,
                    max_u_err_pct=100 * (sc["max_displacement_m"] / m_d - 1),
                    rmsd_pct_of_dem_max=100 * physics.displacement_rmsd(c["u"], d["u"]) / m_d,
                    dem_verdicts=_verdicts(sd),
                    dem_valid=sd["valid"],
                    same_deformed=sd["deformed"] == sc["deformed"],
                    same_fractured=sd["fractured"] == sc["fractured"],
                    contact_mech_s=c["mech"],
                    dem_mech_s=d["mech"],
                    load=os.getloadavg()[0],
                )
                rows.append(row)
                print(
                    f"{pack:<9} {cid:<4} {label:<22} contact {row['contact_max_u_mm']:.5f} mm "
                    f"{label} {row['dem_max_u_mm']:.5f} mm err {row['max_u_err_pct']:+.2f} % "
                    f"RMSD {row['rmsd_pct_of_dem_max']:.2f} % verdicts {row['contact_verdicts']}"
                    f" / {row['dem_verdicts']}",
                    flush=True,
                )
    write_rows(rows, a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
