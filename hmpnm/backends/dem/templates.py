"""DEM inputs rendered from the jinja2 templates in dem_templates/ (StrictUndefined:
a missing value is an error, never an empty string)."""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np

from ..._version import __version__
from ...case.resources import template_dir
from ...errors import BackendError
from ..base import PackSpec

#: Grain density used by the DEM engines (quasi-static results do not depend on it;
#: it sets the time step), kg/m³.
DENSITY = 2650.0


@cache
def environment():
    import jinja2

    return jinja2.Environment(
        loader=jinja2.FileSystemLoader(str(template_dir())),
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
        autoescape=False,
    )


def render(name: str, **context: Any) -> str:
    """Render template ``name`` with ``context``; a missing variable raises."""
    import jinja2

    try:
        return environment().get_template(name).render(**context)
    except jinja2.UndefinedError as exc:
        raise BackendError(f"template {name}: {exc.message}") from None


def support_codes(spec: PackSpec) -> list[str]:
    """One string per grain row: F held, X / Y held in x / y only, . free."""
    m = spec.n + 1
    fx, fy = spec.fixed[:, 0], spec.fixed[:, 1]
    codes = np.where(fx & fy, "F", np.where(fx, "X", np.where(fy, "Y", ".")))
    return ["".join(codes[j * m : (j + 1) * m]) for j in range(m)]


def check_lattice(spec: PackSpec) -> float:
    """The lattice spacing; the templates rebuild the grains from it."""
    m = spec.n + 1
    spacing = float(spec.positions[1, 0] - spec.positions[0, 0])
    jj, ii = np.divmod(np.arange(m * m), m)
    expect = np.column_stack([ii * spacing, jj * spacing])
    if not np.allclose(spec.positions, expect, rtol=0, atol=1e-12 * spacing):
        raise BackendError("DEM templates need the undeformed square lattice as positions")
    return spacing


def _common_context(spec: PackSpec, mode: str, extra: dict[str, Any]) -> dict[str, Any]:
    """The variables every DEM template shares (SI units): the lattice, the
    contact material (Young's modulus 2(1 − ν²)E* of the engines' Hertz laws)."""
    nu = spec.poisson_ratio
    return {
        "version": __version__,
        "mode": mode,
        "case_id": extra.pop("case_id", "custom"),
        "n": spec.n,
        "radius": spec.radius,
        "spacing": check_lattice(spec),
        "h0": spec.initial_overlap,
        "f0": spec.confining_force,
        "young": 2.0 * (1.0 - nu**2) * spec.effective_modulus,
        "poisson": nu,
        "friction": spec.friction_coefficient,
        "density": DENSITY,
    }


def yade_context(spec: PackSpec, mode: str = "worker", **extra: Any) -> dict[str, Any]:
    """The variables of dem_templates/yade_scene.py.j2 for a pack."""
    dem = spec.dem
    ctx = _common_context(spec, mode, extra)
    ctx.update(
        domain=spec.domain,
        damping=dem.damping,
        timestep_safety=dem.timestep_safety,
        unbalanced_tol=dem.unbalanced_tol,
        max_steps=dem.max_steps,
        supports=support_codes(spec),
    )
    ctx.update(extra)
    return ctx


def render_yade(spec: PackSpec, mode: str = "worker", **extra: Any) -> str:
    """The YADE scene script for ``spec`` (mode "worker" or "standalone")."""
    return render("yade_scene.py.j2", **yade_context(spec, mode, **extra))


#: LIGGGHTS needs soft_particles below this Young's modulus (SI), Pa.
LIGGGHTS_SOFT_LIMIT = 5e6
#: Coefficient of restitution of the LIGGGHTS contacts (damping of collisions).
RESTITUTION = 0.5


def liggghts_atom_types(spec: PackSpec) -> np.ndarray:
    """1 free, 2 held, 3 held in y only, 4 held in x only."""
    fx, fy = spec.fixed[:, 0], spec.fixed[:, 1]
    return np.where(fx & fy, 2, np.where(fy, 3, np.where(fx, 4, 1)))


def liggghts_context(spec: PackSpec, mode: str = "worker", **extra: Any) -> dict[str, Any]:
    """The variables of dem_templates/liggghts_*.j2 for a pack (SI units)."""
    import math

    a = spec.radius
    ctx = _common_context(spec, mode, extra)
    young = ctx["young"]
    mass = 4.0 / 3.0 * math.pi * a**3 * DENSITY
    k0 = 2.0 * spec.effective_modulus * math.sqrt(a * spec.initial_overlap / 2.0)
    types = liggghts_atom_types(spec)
    ctx.update(
        tangential="history" if spec.friction_coefficient > 0 else "no_history",
        restitution=RESTITUTION,
        soft_particles=young < LIGGGHTS_SOFT_LIMIT,
        skin=0.2 * a,
        # the same fraction of the P-wave step as YADE's utils.PWaveTimeStep()
        timestep=spec.dem.timestep_safety * a * math.sqrt(DENSITY / young),
        mass=mass,
        # Critical viscous damping of the lowest axial chain mode, ω1 = √(K0/m)·π/n.
        gamma=2.0 * mass * math.sqrt(k0 / mass) * math.pi / max(spec.n, 1),
        data_file="lattice.data",
        atoms=[
            {"id": k + 1, "type": int(types[k]), "x": float(x), "y": float(y)}
            for k, (x, y) in enumerate(spec.positions)
        ],
        lo=-3.0 * a,
        hi=spec.n * ctx["spacing"] + 3.0 * a,
    )
    ctx.update(extra)
    return ctx


def liggghts_files(ctx: dict[str, Any]) -> dict[str, str]:
    """The LIGGGHTS deck and data file of a :func:`liggghts_context`: {"deck", "data"}."""
    return {
        "deck": render("liggghts_deck.in.j2", **ctx),
        "data": render("liggghts_lattice.data.j2", **ctx),
    }


def render_liggghts(spec: PackSpec, mode: str = "worker", **extra: Any) -> dict[str, str]:
    """The LIGGGHTS deck and data file of ``spec``: {"deck": text, "data": text}."""
    return liggghts_files(liggghts_context(spec, mode, **extra))
