"""Reproduce the paper's parametric study: S1–S50 on the spring backend, with a report.

    python workflows/paper_reproduction.py [--out reproduction] [--workers N] [--n 50]

The same as ``hmpnm reproduce``: a resumable sweep in OUT/sweep, then
OUT/report.md with its figures (OUT/figures/*.png, each with the CSV of its
numbers) and the table of the paper's statements against ours
(OUT/agreement.csv).  See docs/report.md for how to read it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hmpnm.studies.reproduce import reproduce


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("reproduction"))
    parser.add_argument("--workers", type=int)
    parser.add_argument("--n", type=int, help="lattice size (default the paper's 50)")
    args = parser.parse_args(argv)
    info = reproduce(args.out, workers=args.workers, n=args.n)
    print(
        f"sweep {info['sweep_s']:.1f} s, total {info['total_s']:.1f} s; "
        f"{info['agree']} statements agree, {info['disagree']} disagree"
    )
    print(f"report: {(args.out / 'report.md').resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
