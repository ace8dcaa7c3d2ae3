"""Regime bounds by pack and backend: the paper's open question (§4).

    python workflows/regime_bounds.py [--out regime_bounds] [--n 50] [--seeds 0-4]
        [--configs square/spring,square/contact,hexagonal/contact,random/contact] [--reuse]

Per pack/backend: ``hmpnm reproduce`` of the paper's S1–S50 (its report in
OUT/PACK-BACKEND/report.md; a random pack on every seed of ``--seeds``, radii,
placement and throat radii, so the verdicts read "k of N seeds") and a sweep of
four cases beyond the paper's bounds (BC1, BC2 past Pc/Pfrac = 0.1; BV1, BV2
past Pv/Pfrac = 0.01) in OUT/PACK-BACKEND/beyond; then OUT/regime_bounds.csv
(per configuration, over every run: the smallest Pc/Pfrac, Pv/Pfrac and
P_max/Pfrac among the valid deformed runs and the largest among the valid
undeformed ones; the runs that failed, a solver that did not converge, counted
apart) and OUT/regime_bounds.png.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import pandas as pd

from hmpnm.case import on_seed, paper
from hmpnm.cli.options import seed_list
from hmpnm.io.figures.regime import regime_bounds_figure
from hmpnm.io.figures.style import save
from hmpnm.jobs.rows import load_rows
from hmpnm.jobs.sweep import sweep
from hmpnm.studies.regime_bounds import bounds_table
from hmpnm.studies.reproduce import reproduce

#: Cases beyond the paper's bounds (none of S1–S50 reaches Pc/Pfrac = 0.1, and the
#: two past Pv/Pfrac = 0.01, S8 and S16, fracture): S17 with these changes.
BEYOND = {
    "BC1": {  # Pc/Pfrac 0.13: soft grains, water-like invader, slow
        "fluids.interfacial_tension_N_per_m": 0.07,
        "fluids.invading_viscosity_Pa_s": 1e-3,
        "grains.effective_modulus_Pa": 5e4,
        "grains.confining_stress_Pa": 250.0,
        "injection.rate_m3_per_s": 1e-8,
    },
    "BC2": {  # Pc/Pfrac 0.30
        "fluids.interfacial_tension_N_per_m": 0.07,
        "fluids.invading_viscosity_Pa_s": 1e-3,
        "grains.effective_modulus_Pa": 1e4,
        "grains.confining_stress_Pa": 100.0,
        "injection.rate_m3_per_s": 1e-8,
    },
    "BV1": {  # Pv/Pfrac 0.055: viscous invader, fast, stiff and confined grains
        "fluids.invading_viscosity_Pa_s": 0.1,
        "grains.effective_modulus_Pa": 5e6,
        "grains.confining_stress_Pa": 2e4,
        "injection.rate_m3_per_s": 1e-5,
    },
    "BV2": {  # Pv/Pfrac 0.27
        "fluids.invading_viscosity_Pa_s": 0.5,
        "grains.effective_modulus_Pa": 5e6,
        "grains.confining_stress_Pa": 2e4,
        "injection.rate_m3_per_s": 1e-5,
    },
}


def beyond_cases(pack: str, n: int, seeds: list[int]) -> list:
    """The beyond-bound cases on ``pack`` at size n (random: on every seed)."""
    base = [paper("S17").replace(**ch, case_id=cid) for cid, ch in BEYOND.items()]
    base = [c.replace(**{"network.pack": pack, "network.n": n}) for c in base]
    if pack != "random":
        return base
    return [on_seed(c, k) for c in base for k in seeds]


def _runs(folder: Path) -> pd.DataFrame:
    """Every run's row of a sweep folder (not seed means)."""
    return pd.DataFrame.from_dict(load_rows(folder), orient="index")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("regime_bounds"))
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--seeds", type=seed_list, default=[0, 1, 2, 3, 4])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--configs", default="square/spring,square/contact,hexagonal/contact,random/contact"
    )
    ap.add_argument(
        "--reuse",
        action="store_true",
        help="read back a configuration whose sweeps an earlier run of this script finished",
    )
    a = ap.parse_args(argv)
    tables = {}
    for config in a.configs.split(","):
        pack, backend = config.split("/")
        t0 = time.perf_counter()
        folder = a.out / config.replace("/", "-")
        if a.reuse and (folder / "beyond" / "results.csv").exists():
            tables[config] = pd.concat([_runs(folder / "sweep"), _runs(folder / "beyond")])
            print(f"{config}: {len(tables[config])} runs read back from {folder}", flush=True)
            continue
        seeds = a.seeds if pack == "random" else None
        info = reproduce(
            folder, workers=a.workers, n=a.n, seeds=seeds, beside=None,
            sets={"network.pack": pack}, backend=backend,
        )  # fmt: skip
        sweep(
            beyond_cases(pack, a.n, a.seeds), folder / "beyond", workers=a.workers,
            backend=backend, save_runs=False,
        )  # fmt: skip
        tables[config] = pd.concat([_runs(folder / "sweep"), _runs(folder / "beyond")])
        print(
            f"{config}: {len(tables[config])} runs in {time.perf_counter() - t0:.1f} s; "
            f"{info['agree']} statements agree, {info['disagree']} disagree, "
            f"{info['not_checked']} not checked, {info['invalid']} outside validity, "
            f"{info['failed']} failed",
            flush=True,
        )
    table = bounds_table(tables)
    table["n"] = a.n
    table["seeds"] = [len(a.seeds) if c.startswith("random") else 1 for c in table.index]
    table["load"] = os.getloadavg()[0]
    table.to_csv(a.out / "regime_bounds.csv")
    save(regime_bounds_figure(tables), a.out / "regime_bounds.png")
    with pd.option_context("display.width", 200, "display.max_columns", 30):
        print(table.T.to_string())
    return 0


if __name__ == "__main__":
    sys.exit(main())
