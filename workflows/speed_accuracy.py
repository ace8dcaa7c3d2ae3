"""Speed against accuracy of hmpnm's methods on contrasting paper cases.

    python workflows/speed_accuracy.py [--out speed_accuracy] [--n-spring 50] [--n-dem 20]

Same as ``hmpnm chart speed-accuracy``: OUT/speed_accuracy.csv (one row per
case × method: wall time and errors against the family's reference) and
OUT/speed_accuracy.png (log wall time against log error, Pareto fronts).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hmpnm.studies.speed_accuracy import best_per_regime, study


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("speed_accuracy"))
    parser.add_argument("--n-spring", type=int, default=50)
    parser.add_argument("--n-dem", type=int, default=20)
    args = parser.parse_args(argv)
    table = study(
        args.out,
        n_spring=args.n_spring,
        n_dem=args.n_dem,
        progress=lambda s: print(s, file=sys.stderr, flush=True),
    )
    print(best_per_regime(table).to_string(index=False))
    print(f"wrote {args.out / 'speed_accuracy.csv'} and speed_accuracy.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
