"""Why YADE is stiffer than LIGGGHTS (and contact) on S3: one change at a time.

YADE's ``Ig2_Sphere_Sphere_ScGeom`` (``avoidGranularRatcheting = True``, its default,
which the hmpnm scene keeps) computes the shear increment as
α·(v_j − v_i) − a(ω_i + ω_j) × n with α = 2a/(2a − δ): the translational part is
scaled by α, the torque arm is the contact point's a − δ/2 (ScGeom::getIncidentVel,
Law2_ScGeom_MindlinPhys_Mindlin). That is LIGGGHTS' kinematics (arm a − δ/2) times
α, i.e. an effective Mindlin stiffness α·kt; on S3 and S11 (h0 = 0.36a) α = 1.216.
This script runs, every 25 events, at ``[dem] unbalanced_tol`` 1e-5 (both engines
converged, bench_contact.py --parts dem_tolerance):

* LIGGGHTS; YADE as shipped; YADE with ``avoidGranularRatcheting=False`` (only the
  rendered scene changes, in this process);
* contact as shipped; contact with kt × α0 (α0 = 2a/(2a − h0)).

Nothing here is shipped in hmpnm: the two variants are patched in this process.

    python benchmarks/bench_dem_gap.py [--cases S3:20 S11:20 S17:20]
        [--out docs/data/bench_dem_gap.csv]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from _common import write_rows

import hmpnm
import hmpnm.backends.contact as contact_backend
import hmpnm.backends.dem.templates as templates
from hmpnm import network, physics
from hmpnm.backends.base import pack_spec
from hmpnm.case import paper

TOL = 1e-5
IG2 = "[Ig2_Sphere_Sphere_ScGeom()]"
IG2_OFF = "[Ig2_Sphere_Sphere_ScGeom(avoidGranularRatcheting=False)]"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["S3:20", "S11:20", "S17:20"])
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results" / "bench_dem_gap.csv"
    )
    args = parser.parse_args(argv)
    render, shear_modulus = templates.render_yade, contact_backend.mindlin_shear_modulus
    state = {"ratcheting": True, "kt_factor": 1.0}

    def render_variant(spec, mode="worker", **extra):
        text = render(spec, mode, **extra)
        if not state["ratcheting"]:
            assert text.count(IG2) == 1, "the YADE scene's Ig2 line changed"
            text = text.replace(IG2, IG2_OFF)
        return text

    templates.render_yade = render_variant
    contact_backend.mindlin_shear_modulus = lambda e, nu: state["kt_factor"] * shear_modulus(e, nu)
    rows = []
    for item in args.cases:
        case_id, n = item.split(":")
        case = paper(case_id).replace(**{"network.n": int(n)})
        spec = pack_spec(network.from_case(case), case)
        alpha0 = 2 * spec.radius / (2 * spec.radius - spec.initial_overlap)
        dem_case = case.replace(**{"dem.unbalanced_tol": TOL})
        variants = [
            ("liggghts", "liggghts", dem_case, True, 1.0),
            ("yade", "yade", dem_case, True, 1.0),
            ("yade avoidGranularRatcheting=False", "yade", dem_case, False, 1.0),
            ("contact", "contact", case, True, 1.0),
            ("contact kt x alpha0", "contact", case, True, alpha0),
        ]
        out = {}
        for label, backend, c, ratcheting, factor in variants:
            state.update(ratcheting=ratcheting, kt_factor=factor)
            r = hmpnm.run(c, backend=backend, coupling_every=25, refine_coupling=False)
            out[label] = (r.summary, r.fields["grain_displacement_m"])
        state.update(ratcheting=True, kt_factor=1.0)
        s_l, u_l = out["liggghts"]
        s_y, u_y = out["yade"]
        m_l, m_y = s_l["max_displacement_m"], s_y["max_displacement_m"]
        for label, (s, u) in out.items():
            m = s["max_displacement_m"]
            rows.append(
                {
                    "case": case_id,
                    "n": int(n),
                    "variant": label,
                    "dem_tol": TOL if not label.startswith("contact") else "",
                    "alpha0": alpha0,
                    "max_u_mm": 1e3 * m,
                    "vs_liggghts_pct": 100 * (m / m_l - 1),
                    "rmsd_vs_liggghts_pct": 100 * physics.displacement_rmsd(u, u_l) / m_l,
                    "vs_yade_pct": 100 * (m / m_y - 1),
                    "rmsd_vs_yade_pct": 100 * physics.displacement_rmsd(u, u_y) / m_y,
                    "mech_s": s["wall_time_s"]["mechanics"],
                }
            )
            print(" | ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                             for k, v in rows[-1].items()), flush=True)  # fmt: skip
        write_rows(rows, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
