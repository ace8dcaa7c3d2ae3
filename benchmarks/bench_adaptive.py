"""The error-controlled coupling interval against contact coupled at every event.

For each paper case at each ``--n``: ``contact`` coupled at every event (the
reference), every 25 events (the fixed default), and with ``coupling_motion_tol``
at each ``--tols``.  Per run: max |u|, its error against the reference, the
deformed and valid verdicts (same as the reference's or not), mechanics solves,
motion checks, wall and CPU seconds (the machine is shared: CPU time is the
fairer cost; the speed-up is the reference's over the run's, both in this
process).  A run that raises (e.g. MechanicsDidNotConverge) is a row with its
error message.  Prints a table and writes docs/data/bench_adaptive_n{N}{TAG}.csv.

    python benchmarks/bench_adaptive.py [--n 20 50] [--cases S1-S50 | S17,S5] [--tols 0.05,0.1]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from _common import write_rows

import hmpnm
from hmpnm.case import paper

DATA = Path(__file__).resolve().parents[1] / "docs/data"


def _cases(text: str) -> list[str]:
    if "-" in text and "," not in text:
        lo, hi = (int(t.lstrip("S")) for t in text.split("-"))
        return [f"S{i}" for i in range(lo, hi + 1)]
    return [t.strip() for t in text.split(",") if t.strip()]


def _one(case, label: str, **kw) -> dict:
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        s = hmpnm.run(case, backend="contact", refine_coupling=False, **kw).summary
    except Exception as exc:  # a row says what was raised
        return {"method": label, "failed": f"{type(exc).__name__}: {str(exc)[:160]}"}
    return {
        "method": label,
        "max_displacement_m": s["max_displacement_m"],
        "deformed": s["deformed"],
        "valid": s["valid"],
        "solves": s["coupling_steps"],
        "motion_checks": s["coupling"]["motion_checks"],
        "wall_s": time.perf_counter() - t0,
        "cpu_s": time.process_time() - c0,
        "failed": "",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[20, 50])
    ap.add_argument("--cases", default="S1-S50")
    ap.add_argument("--tols", default="0.05,0.1")
    ap.add_argument("--tag", default="", help="appended to the CSV's name")
    a = ap.parse_args(argv)
    tols = [float(t) for t in a.tols.split(",")]
    hmpnm.run(paper("S1").replace(**{"network.n": 10}), backend="contact")  # compiled, warm
    for n in a.n:
        rows = []
        for cid in _cases(a.cases):
            case = paper(cid).replace(**{"network.n": n})
            ref = _one(case, "every event", coupling_every=1)
            runs = [ref, _one(case, "every 25", coupling_every=25)]
            runs += [_one(case, f"motion {t:g}", coupling_motion_tol=t) for t in tols]
            for r in runs:
                row = {"case": cid, "n": n, **r}
                if not ref["failed"] and not r["failed"]:
                    u0 = ref["max_displacement_m"]
                    row["err_max_u"] = abs(r["max_displacement_m"] / u0 - 1) if u0 > 0 else 0.0
                    row["same_verdicts"] = (r["deformed"], r["valid"]) == (
                        ref["deformed"],
                        ref["valid"],
                    )
                    row["speedup_cpu"] = ref["cpu_s"] / r["cpu_s"]
                rows.append(row)
                err = row.get("err_max_u")
                print(
                    f"{cid:4s} n={n:3d} {r['method']:12s} "
                    + (
                        r["failed"][:90]
                        if r["failed"]
                        else f"max|u| {r['max_displacement_m'] * 1e3:9.5f} mm "
                        f"err {100 * err if err is not None else float('nan'):7.3f} % "
                        f"solves {r['solves']:5d} checks {r['motion_checks']:5d} "
                        f"cpu {r['cpu_s']:7.2f} s valid {r['valid']} deformed {r['deformed']}"
                    ),
                    flush=True,
                )
            write_rows(rows, DATA / f"bench_adaptive_n{n}{a.tag}.csv")  # as it goes: a long run
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
