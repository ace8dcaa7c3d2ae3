"""`--fidelity auto` against every-event spring over the paper's S1–S50.

Runs both sweeps, one after the other in this process (same machine state),
and checks what auto must keep: the same deformed yes/no for every case and
max |u| within 10 % where deformed.  Prints both wall times and their ratio,
writes benchmarks/results/bench_fidelity.csv.

    python benchmarks/bench_fidelity.py [--n 50] [--workers 2]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import pandas as pd

from hmpnm.case import paper, paper_ids
from hmpnm.jobs.sweep import sweep


def compare(ref: pd.DataFrame, auto: pd.DataFrame) -> pd.DataFrame:
    """Per case: both deformed flags and max |u|, and whether auto keeps the answer."""
    t = pd.DataFrame(
        {
            "deformed_every_event": ref["deformed"].astype(bool),
            "deformed_auto": auto["deformed"].astype(bool),
            "max_u_every_event_m": ref["max_displacement_m"],
            "max_u_auto_m": auto["max_displacement_m"],
            "auto_backend": auto.get("fidelity_backend"),
            "auto_flow_mode": auto.get("fidelity_flow_mode"),
        }
    )
    t["rel_err_max_u"] = (t["max_u_auto_m"] / t["max_u_every_event_m"] - 1).abs()
    t["same_deformed"] = t["deformed_every_event"] == t["deformed_auto"]
    t["ok"] = t["same_deformed"] & (~t["deformed_every_event"] | (t["rel_err_max_u"] <= 0.10))
    return t


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=50)
    parser.add_argument("--workers", type=int)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_fidelity.csv"
    )
    args = parser.parse_args(argv)
    cases = [paper(i).replace(**{"network.n": args.n}) for i in paper_ids()]
    with tempfile.TemporaryDirectory() as tmp:
        ref = sweep(
            cases,
            Path(tmp) / "every_event",
            workers=args.workers,
            save_runs=False,
            backend="spring",
            coupling_every=1,
        )
        auto = sweep(
            cases, Path(tmp) / "auto", workers=args.workers, save_runs=False, fidelity="auto"
        )
    t = compare(ref.table, auto.table)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    t.to_csv(args.out)
    bad = t[~t["ok"]]
    deformed = t[t["deformed_every_event"]]
    print(
        f"every-event spring sweep: {ref.wall_s:.1f} s; auto sweep: {auto.wall_s:.1f} s "
        f"({ref.wall_s / auto.wall_s:.2f}x faster)"
    )
    print(
        f"deformed yes/no agree on {int(t['same_deformed'].sum())} of {len(t)} cases; "
        f"largest max |u| error where deformed: {deformed['rel_err_max_u'].max():.4f} "
        f"({deformed['rel_err_max_u'].idxmax()})"
    )
    print(
        "auto's choices:",
        t["auto_backend"].value_counts().to_dict(),
        t["auto_flow_mode"].value_counts().to_dict(),
    )
    if len(bad):
        print("NOT kept:", ", ".join(bad.index))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0 if bad.empty else 1


if __name__ == "__main__":
    sys.exit(main())
