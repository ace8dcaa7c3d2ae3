"""Mechanics rows of ``hmpnm validate``: S17's max |u| against the lattice size and
over network seeds, per mechanics backend (each a dict of a validation row's
fields: check, measured, reference, source, tolerance, status, note)."""

from __future__ import annotations

import numpy as np

from ..case import paper
from ..jobs.run import run


def lattice_convergence(backend: str, ns: tuple[int, ...]) -> dict[str, str]:
    """S17's max |u| at each lattice size ``ns`` on ``backend``; passes if the last
    doubling moves it by ≤ 10 %."""
    u = [
        run(paper("S17").replace(**{"network.n": n}), backend=backend).summary["max_displacement_m"]
        for n in ns
    ]
    change = abs(u[-1] / u[-2] - 1)
    return dict(
        check=f"lattice-size convergence of S17's max |u| on {backend}",
        measured=", ".join(f"{x * 1e3:.3f} mm (n = {n})" for n, x in zip(ns, u, strict=True)),
        reference="a continuum answer independent of the lattice size",
        source="mesh convergence",
        tolerance=f"≤ 10 % change from n = {ns[-2]} to {ns[-1]}",
        status="pass" if change <= 0.10 else "fail",
        note=f"change {change:.1%}",
    )


def seed_spread(backend: str, n: int, seeds: int) -> dict[str, str]:
    """S17's max |u| over network seeds 0 … seeds − 1: what a single-seed label means."""
    u = np.array(
        [
            run(
                paper("S17").replace(**{"network.n": n, "network.seed": k}), backend=backend
            ).summary["max_displacement_m"]
            for k in range(seeds)
        ]
    )
    cv = float(u.std() / u.mean())
    return dict(
        check=f"seed spread of S17's max |u| on {backend} (n = {n}, seeds 0–{seeds - 1})",
        measured=f"{1e3 * u.mean():.4f} ± {1e3 * u.std():.4f} mm (sd/mean {cv:.1%}; "
        f"{1e3 * u.min():.4f}–{1e3 * u.max():.4f} mm)",
        reference="an answer that does not depend on the network's random throat radii",
        source="the paper's labels are single-seed (issue 15)",
        tolerance="sd/mean ≤ 10 %",
        status="pass" if cv <= 0.10 else "fail",
        note=f"max/min {u.max() / u.min():.2f}",
    )
