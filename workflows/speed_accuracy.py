"""Speed against accuracy of hmpnm's methods against a converged DEM reference.

    python workflows/speed_accuracy.py [--out speed_accuracy] [--n 20]

Same as ``hmpnm chart speed-accuracy``: OUT/speed_accuracy.csv (one row per
case × method: wall time and errors against LIGGGHTS coupled at the interval
where halving it moves max |u| by < 2 %, that interval and whether it
converged; the ladder at ``[dem] unbalanced_tol`` 1e-5), OUT/model_errors.csv
(the rows ``--fidelity auto`` reads, shipped as data/model_errors.csv) and OUT/speed_accuracy.png.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hmpnm.cli.options import DEM_TOL
from hmpnm.studies.speed_accuracy import REF_DEM_TOL, best_per_regime, study


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("speed_accuracy"))
    parser.add_argument("--n", type=int, default=20)
    parser.add_argument("--overwrite", action="store_true")
    parser.add_argument(
        "--reference-dem-tol",
        type=DEM_TOL,
        default=REF_DEM_TOL,
        help=f"[dem] unbalanced_tol of the reference ladder (default {REF_DEM_TOL:g})",
    )
    args = parser.parse_args(argv)
    table = study(
        args.out,
        n=args.n,
        overwrite=args.overwrite,
        reference_dem_tol=args.reference_dem_tol,
        progress=lambda s: print(s, file=sys.stderr, flush=True),
    )
    print(best_per_regime(table).to_string(index=False))
    print(f"wrote {args.out / 'speed_accuracy.csv'}, model_errors.csv and speed_accuracy.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
