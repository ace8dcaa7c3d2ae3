"""Moving against fixed pore volumes on all 50 paper cases (spring, every event, n = 50).

Issue 15: "make it the default if it moves results by more than 1 %".  Runs each
case both ways (``hmpnm.studies.pore_volumes.effect``), prints the cases whose
breakthrough saturation, max |u| or P_max moves by more than 1 %, and the
largest change among runs within the model's validity, and writes
docs/data/pore_volumes_sweep.csv.

    python benchmarks/pore_volumes_sweep.py [--n 50] [--workers 2] [--out PATH]
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

CHANGES = ["S_bt_change", "max_u_m_change", "P_max_Pa_change"]


def _one(args: tuple[str, int]) -> pd.DataFrame:
    from hmpnm.studies.pore_volumes import effect

    cid, n = args
    return effect(n=n, cases=[cid])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parents[1] / "docs/data/pore_volumes_sweep.csv",
    )
    a = ap.parse_args()
    cases = [f"S{i}" for i in range(1, 51)]
    with ProcessPoolExecutor(a.workers) as ex:
        table = pd.concat(list(ex.map(_one, [(c, a.n) for c in cases])), ignore_index=True)
    table["worst_change"] = table[CHANGES].abs().max(axis=1)
    table["valid"] = table["valid_fixed"] & table["valid_moving"]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_csv(a.out, index=False)
    cols = ["case", "valid", *CHANGES]
    print(table.loc[table["worst_change"] > 0.01, cols].to_string(index=False))
    valid = table[table["valid"]]
    k = int(np.argmax(valid["worst_change"].to_numpy()))
    print(
        f"within validity ({len(valid)} of {len(table)} cases): largest change "
        f"{valid['worst_change'].iloc[k]:.2%} ({valid['case'].iloc[k]}); "
        f"cases above 1 %: {int((valid['worst_change'] > 0.01).sum())}"
    )
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
