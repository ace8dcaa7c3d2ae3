"""What benchmarks/bench_contact.py's parts share: one coupled run, verdicts, rows,
and the DEM references' relaxation tolerance (part dem_tolerance)."""

from __future__ import annotations

import time

import hmpnm
from hmpnm.case import paper

EVERY = 25
TOL_CASES = [("S3", 20), ("S3", 50), ("S17", 20)]
TOLS = (1e-3, 1e-4, 1e-5, 1e-6)
CONVERGED_PCT = 0.1  # a tolerance is converged when max |u| moves less than this to the next
# The DEM references' [dem] unbalanced_tol: per case the loosest tolerance whose
# max |u| moves < CONVERGED_PCT to the next tighter one, per engine the tightest over
# every issue-13 case (part dem_tolerance with --tol-cases; docs/backends.md: S15
# needs 1e-5 on LIGGGHTS, S3 n = 50 and S35 on YADE). The engines' default stays 1e-3.
REFERENCE_TOL = {"liggghts": 1e-5, "yade": 1e-5}
DEFAULT_TOL = 1e-3  # DemSettings.unbalanced_tol: what rows without dem_tol used


def _run(case, backend, every=EVERY, options=None):
    t0 = time.perf_counter()
    r = hmpnm.run(
        case, backend=backend, coupling_every=every, refine_coupling=False,
        backend_options=options,
    )  # fmt: skip
    s = r.summary
    return {
        "summary": s,
        "u": r.fields["grain_displacement_m"],
        "wall": time.perf_counter() - t0,
        "mech": s["wall_time_s"]["mechanics"],
    }


def _dem_case(case, tol):
    return case if tol is None else case.replace(**{"dem.unbalanced_tol": tol})


def dem_tolerance(rows, cases=TOL_CASES, engines=("liggghts", "yade")) -> dict[str, float]:
    """max |u| of each DEM engine at ``[dem] unbalanced_tol`` 1e-3, 1e-4, 1e-5 (and
    1e-6 when 1e-5 still moves by CONVERGED_PCT or more), every 25 events. Per case
    the converged tolerance is the loosest one whose max |u| moves less than
    CONVERGED_PCT to the next tighter one (and to every tighter one measured); per
    engine, the tightest over the cases."""
    chosen: dict[str, float] = {}
    for case_id, n in cases:
        case = paper(case_id).replace(**{"network.n": n})
        c = _run(case, "contact")
        m_c = c["summary"]["max_displacement_m"]
        for dem in engines:
            maxu: list[float] = []
            for tol in TOLS:
                if len(maxu) == 3 and abs(100 * (maxu[2] / maxu[1] - 1)) < CONVERGED_PCT:
                    break
                d = _run(_dem_case(case, tol), dem)
                sd = d["summary"]
                maxu.append(sd["max_displacement_m"])
                rows.append(
                    {
                        "part": "dem_tolerance",
                        "case": case_id,
                        "n": n,
                        "dem": dem,
                        "coupling_every": EVERY,
                        "dem_tol": tol,
                        "dem_max_u_mm": 1e3 * maxu[-1],
                        "change_from_looser_pct": (
                            100 * (maxu[-1] / maxu[-2] - 1) if len(maxu) > 1 else None
                        ),
                        "contact_max_u_mm": 1e3 * m_c,
                        "max_u_err_pct": 100 * (m_c / maxu[-1] - 1),
                        "dem_verdicts": _verdicts(sd),
                        "dem_mech_s": d["mech"],
                        "dem_run_s": d["wall"],
                        "mech_iterations": sd["solver"]["mechanics_iterations"],
                    }
                )
                _print_row(rows[-1])
            # the loosest tolerance within CONVERGED_PCT of every tighter one measured
            # (so a zero step, two tolerances stopping at the same check, is not enough)
            ok = [
                TOLS[i]
                for i in range(len(maxu) - 1)
                if all(abs(100 * (m / maxu[i] - 1)) < CONVERGED_PCT for m in maxu[i + 1 :])
            ]
            tol_case = ok[0] if ok else float("nan")  # nan: not converged at 1e-6
            rows.append(
                {"part": "dem_tolerance_choice", "case": case_id, "n": n, "dem": dem,
                 "dem_tol": tol_case}
            )  # fmt: skip
            _print_row(rows[-1])
            chosen[dem] = min(chosen.get(dem, 1.0), tol_case)
    for dem, tol in chosen.items():
        rows.append({"part": "dem_tolerance_choice", "case": "all", "dem": dem, "dem_tol": tol})
        _print_row(rows[-1])
    return chosen


def _verdicts(s) -> str:
    flags = [k for k in ("deformed", "fractured", "rearranged", "unstable") if s.get(k)]
    return "+".join(flags) or "elastic"


def _key(r: dict) -> tuple:
    return tuple(r.get(k) for k in ("part", "case", "n", "dem", "dem_tol", "seed"))


def _parse(v: str):
    for kind in (int, float):
        try:
            return kind(v)
        except ValueError:
            pass
    return {"True": True, "False": False}.get(v, v)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _print_row(row) -> None:
    print(" | ".join(f"{k}={_fmt(v)}" for k, v in row.items()), flush=True)
