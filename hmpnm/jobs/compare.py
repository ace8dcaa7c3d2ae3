"""``compare``: one case on several backends, their displacement fields side by side."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..backends import get as get_backend
from ..backends import names as backend_names
from ..case import Case, resolve
from ..errors import CaseError
from ..io.outdir import holding, replacing
from ..physics import displacement_rmsd
from .run import run


def compare(
    case: Case | str | Path,
    backends: list[str],
    *,
    out: str | Path | None = None,
    overwrite: bool = False,
    coupling_every: int | None = None,
    progress: Callable[[str], None] | None = None,
    **run_options: Any,
) -> dict[str, Any]:
    """Run ``case`` on each backend at exactly the same coupling interval (never
    refined) and compare the grains' final displacement fields.  Returns
    {"table": DataFrame, "results": {...}}; with ``out``, compare.csv and
    compare.png are written there, whole or not at all.

    The interval is ``coupling_every``, else the case's, else the largest default
    of the backends compared (so that only the mechanics differs).
    """
    import pandas as pd

    case = resolve(case)
    if not backends:
        raise CaseError("compare: name at least one backend")
    twice = sorted({b for b in backends if list(backends).count(b) > 1})
    if twice:
        raise CaseError(f"compare: {', '.join(twice)} named twice; name each backend once")
    unknown = [b for b in backends if b not in backend_names()]
    if unknown:
        raise CaseError(
            f"compare: unknown backend {unknown[0]!r}; known: {', '.join(backend_names())}"
        )
    with holding(out, "compare", overwrite=overwrite):
        classes = {b: get_backend(b) for b in backends}
        every = coupling_every or case.run.coupling_every
        if every is None:
            every = max(cls.default_coupling_every for cls in classes.values())
        results = {}
        for b in backends:
            if progress:
                progress(b)
            # refine_coupling=False: every backend runs exactly this interval.
            results[b] = run(
                case, backend=b, coupling_every=every, refine_coupling=False, **run_options
            )
        ref = results[backends[0]]
        u_ref = ref.fields["grain_displacement_m"]
        umax_ref = float(np.hypot(*u_ref.T).max())
        rows = []
        for b, r in results.items():
            s = r.summary
            u = r.fields["grain_displacement_m"]
            rmsd = displacement_rmsd(u, u_ref)
            rows.append(
                {
                    "backend": b,
                    "coupling_every": s["coupling_every_final"],
                    "valid": s["valid"],
                    "max_displacement_m": s["max_displacement_m"],
                    "final_max_displacement_m": float(np.hypot(*u.T).max()),
                    f"rmsd_vs_{backends[0]}_m": rmsd,
                    f"rmsd_over_max_u_{backends[0]}": rmsd / umax_ref if umax_ref > 0 else np.nan,
                    "saturation": s["saturation_at_breakthrough"],
                    "P_max_Pa": s["P_max_Pa"],
                    "deformed": s["deformed"],
                    "fractured": s["fractured"],
                    "rearranged": s["rearranged"],
                    "unstable": s.get("unstable", False),
                    "events": s["events"],
                    "coupling_steps": s["coupling_steps"],
                    "wall_s": s["wall_time_s"]["total"],
                    "mechanics_s": s["wall_time_s"]["mechanics"],
                }
            )
        table = pd.DataFrame(rows).set_index("backend")
        info: dict[str, Any] = {"table": table, "results": results}
        if out is not None:
            from ..io import figures

            out = Path(out)
            with replacing(out, "compare", overwrite=overwrite) as tmp:
                table.to_csv(tmp / "compare.csv")
                figures.save(figures.compare_fields(case.case_id, results), tmp / "compare.png")
            info["figure"] = out / "compare.png"
            info["csv"] = out / "compare.csv"
        return info
