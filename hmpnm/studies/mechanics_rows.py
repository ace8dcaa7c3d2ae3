"""Mechanics rows of ``hmpnm validate``: S17's max |u| against the lattice size and
over network seeds, per mechanics backend (each a dict of a validation row's
fields: check, measured, reference, source, tolerance, status, note)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..backends import get as get_backend
from ..case import paper
from ..jobs.run import run

#: (backend, n, seed) → S17's max |u|, m.
MaxU = Callable[[str, int, int], float]


def s17_max_u(backend: str, n: int, seed: int = 0) -> float:
    """S17's max |u| (m) on ``backend`` (its default coupling) at lattice size ``n``."""
    case = paper("S17").replace(**{"network.n": n, "network.seed": seed})
    return float(run(case, backend=backend).summary["max_displacement_m"])


def not_installed(what: str, backend: str) -> dict[str, str] | None:
    """A "not run" row for ``backend`` if it is not installed here, else None."""
    cls = get_backend(backend)
    if cls.available():
        return None
    return dict(
        check=f"{what} of S17's max |u| on {backend}",
        measured="—",
        reference="—",
        source="—",
        tolerance="—",
        status="not run",
        note=f"{backend} is not installed: {cls.unavailable_reason()}",
    )


def lattice_convergence(
    backend: str, ns: tuple[int, ...], max_u: MaxU = s17_max_u
) -> dict[str, str]:
    """S17's max |u| at each lattice size ``ns`` on ``backend``; passes if the last
    doubling moves it by ≤ 10 %."""
    skipped = not_installed("lattice-size convergence", backend)
    if skipped:
        return skipped
    u = [max_u(backend, n, 0) for n in ns]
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


def seed_spread(backend: str, n: int, seeds: int, max_u: MaxU = s17_max_u) -> dict[str, str]:
    """S17's max |u| over network seeds 0 … seeds − 1: what a single-seed label means."""
    skipped = not_installed("seed spread", backend)
    if skipped:
        return skipped
    u = np.array([max_u(backend, n, k) for k in range(seeds)])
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
