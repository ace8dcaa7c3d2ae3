"""Random polydisperse disk packs made by a packing procedure (MODEL.md §12).

``random_pack`` draws radii uniform in [a_min, a_max], places the disks by random
sequential addition at a loose packing fraction (0.45, less in a box too small for
it) in a box with four rigid
frictionless walls, and compresses them with the walls under the frictionless Hertz
normal law until every wall carries σ' and every grain that carries load is in
equilibrium.  The compression minimises the enthalpy H = U_elastic + σ'·T·Lx·Ly over
the grain centres and both box lengths (at its minimum each wall's stress is σ'):
L-BFGS from the loose state, then Newton with a sparse Hessian to the force tolerance
(``_relax.py``).  Same seed, same pack, bit for bit (on one machine and library set).

Contact law (SI): grains i, j with overlap δ = a_i + a_j − |x_j − x_i| > 0 push with
F = (4/3) E* √R* δ^{3/2}, R* = a_i a_j / (a_i + a_j) — the project's equal-sphere law
(hmpnm.physics.contact.hertz_force) with R* = a/2; a grain and a wall with the same
law, R* = a_i and δ = a_i − (distance from the centre to the wall).  The quasi-2-D
cell is T = 2·a_max thick; a wall's stress is the sum of its contact forces over
(wall length × T), which on the paper's square lattice is F0 = σ'·(2a)·(2a).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hmpnm.errors import CaseError, MechanicsDidNotConverge
from hmpnm.packs import _enthalpy, _relax
from hmpnm.physics.contact import hertz_force

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

WALLS = _enthalpy.WALLS  # ("left", "right", "bottom", "top"): x = 0, x = Lx, y = 0, y = Ly
LOOSE_PACKING_FRACTION = 0.45  # of the random sequential addition (its jamming limit ≈ 0.55)
MAX_GRAINS = 1_000_000
ASPECT_RANGE = (0.05, 20.0)
# The paper's cases reach σ'/E* = 0.5 (S36), where the lattice's grains overlap
# 0.5 of a radius and beyond: past Hertz's range, which the runs' validity limits
# flag (as on the lattice), not the pack; above 1 the packing does not form.
MAX_STRESS_RATIO = 1.0
FORCE_TOL_RANGE = (1e-12, 1e-2)
STRESS_TOL = 1e-2  # each wall's stress within 1 % of σ'


@dataclass(frozen=True, kw_only=True, eq=False)
class WallContacts:
    """The grains touching one wall: indices, overlaps (m) and normal forces (N)."""

    grains: IntArray
    overlaps_m: FloatArray
    forces_N: FloatArray


@dataclass(frozen=True, kw_only=True, eq=False)
class RandomPacking:
    """A random disk pack in equilibrium under σ' on four rigid frictionless walls.

    Grains are in the order their radii were drawn (grain k has the k-th draw) and
    were placed.  Walls at x = 0, x = Lx, y = 0, y = Ly.  Rattlers (grains outside the
    3-core of the contact graph, walls counting as contacts: fewer than the d + 1 = 3
    contacts a frictionless disk needs) carry no force and overlap nothing.
    ``coordination`` is 2·(grain–grain contacts)/(non-rattlers), walls not counted;
    ``coordination_with_walls`` adds each wall contact once to its grain.
    ``max_unbalanced_N`` is the largest |net force| (grain and wall contacts) on a
    non-rattler; the procedure stops below ``force_tol`` × ``mean_contact_force_N``
    (the mean over grain–grain contacts).  ``aspect`` is the box's initial Lx/Ly; the
    walls move independently so the final box (``box``) differs from it by the small
    strain that equalises the four stresses.  ``iterations`` = L-BFGS iterations +
    ``newton_iterations``."""

    positions: FloatArray  # (N, 2) m
    radii: FloatArray  # (N,) m
    box: tuple[float, float]  # (Lx, Ly) m
    thickness_m: float
    contacts: IntArray  # (Nc, 2), i < j, sorted
    overlaps: FloatArray  # (Nc,) m
    contact_forces: FloatArray  # (Nc,) N
    wall_contacts: dict[str, WallContacts]
    wall_stress_Pa: dict[str, float]
    packing_fraction: float
    coordination: float
    coordination_with_walls: float
    rattlers: BoolArray  # (N,)
    mean_contact_force_N: float
    max_unbalanced_N: float
    iterations: int
    newton_iterations: int
    # the inputs
    n_grains: int
    radius_min_m: float
    radius_max_m: float
    confining_stress_Pa: float
    effective_modulus_Pa: float
    seed: int
    aspect: float
    force_tol: float


def _number(name: str, value: object, lo: float, hi: float, *, open_lo: bool = True) -> float:
    """``value`` as a float in (lo, hi] (or [lo, hi]), else CaseError naming ``name``."""
    bad = isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer))
    v = math.nan if bad else float(value)
    ok = not math.isnan(v) and (v > lo if open_lo else v >= lo) and v <= hi
    if not ok:
        left = "(" if open_lo else "["
        raise CaseError(f"random_pack: {name} = {value!r}: allowed range is {left}{lo:g}, {hi:g}]")
    return v


def _validate(
    n_grains: object,
    radius_min_m: object,
    radius_max_m: object,
    confining_stress_Pa: object,
    effective_modulus_Pa: object,
    seed: object,
    aspect: object,
    force_tol: object,
) -> None:
    """Every input check of :func:`random_pack`, one line each (CaseError)."""
    if (
        isinstance(n_grains, bool)
        or not isinstance(n_grains, (int, np.integer))
        or not 4 <= n_grains <= MAX_GRAINS
    ):
        raise CaseError(
            f"random_pack: n_grains = {n_grains!r}: allowed range is integers in [4, {MAX_GRAINS}]"
        )
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise CaseError(f"random_pack: seed = {seed!r}: allowed range is integers ≥ 0")
    a_min = _number("radius_min_m", radius_min_m, 0.0, math.inf)
    if not math.isfinite(a_min):
        raise CaseError(f"random_pack: radius_min_m = {radius_min_m!r}: allowed range is (0, inf)")
    _number("radius_max_m", radius_max_m, a_min, math.inf, open_lo=False)
    if not math.isfinite(float(radius_max_m)):  # type: ignore[arg-type]
        raise CaseError(
            f"random_pack: radius_max_m = {radius_max_m!r}: allowed range is [radius_min_m, inf)"
        )
    e_star = _number("effective_modulus_Pa", effective_modulus_Pa, 0.0, math.inf)
    if not math.isfinite(e_star):
        raise CaseError(
            f"random_pack: effective_modulus_Pa = {effective_modulus_Pa!r}: allowed range is "
            "(0, inf)"
        )
    _number("confining_stress_Pa", confining_stress_Pa, 0.0, MAX_STRESS_RATIO * e_star)
    _number("aspect", aspect, ASPECT_RANGE[0], ASPECT_RANGE[1], open_lo=False)
    _number("force_tol", force_tol, FORCE_TOL_RANGE[0], FORCE_TOL_RANGE[1], open_lo=False)


def hertz_pair_forces(
    overlaps_m: FloatArray, ri_m: FloatArray, rj_m: FloatArray, effective_modulus_Pa: float
) -> FloatArray:
    """Hertz force (4/3) E* √R* δ^{3/2} of grain pairs, R* = a_i a_j/(a_i + a_j), N."""
    r_star = ri_m * rj_m / (ri_m + rj_m)
    return hertz_force(overlaps_m, effective_modulus_Pa, 2.0 * r_star)


def hertz_wall_forces(
    overlaps_m: FloatArray, radii_m: FloatArray, effective_modulus_Pa: float
) -> FloatArray:
    """Hertz force of a grain on a rigid wall, R* = a_i, N."""
    return hertz_force(overlaps_m, effective_modulus_Pa, 2.0 * radii_m)


def net_forces(
    positions_m: FloatArray,
    radii_m: FloatArray,
    box_m: tuple[float, float],
    contacts: IntArray,
    effective_modulus_Pa: float,
) -> FloatArray:
    """Net contact force on every grain (grain–grain pairs listed + all walls), (N, 2) N."""
    x, a = positions_m, radii_m
    d = x[contacts[:, 1]] - x[contacts[:, 0]]
    r = np.linalg.norm(d, axis=1)
    delta = a[contacts[:, 0]] + a[contacts[:, 1]] - r
    f = hertz_pair_forces(delta, a[contacts[:, 0]], a[contacts[:, 1]], effective_modulus_Pa)
    fv = (f / r)[:, None] * d
    n = x.shape[0]
    net = np.zeros((n, 2))
    for k in range(2):
        net[:, k] = np.bincount(contacts[:, 1], fv[:, k], n) - np.bincount(
            contacts[:, 0], fv[:, k], n
        )
    w = _enthalpy.wall_overlaps(x, a, np.asarray(box_m, dtype=float))
    fw = hertz_wall_forces(np.maximum(w, 0.0), a[:, None], effective_modulus_Pa)
    net[:, 0] += fw[:, 0] - fw[:, 1]
    net[:, 1] += fw[:, 2] - fw[:, 3]
    return net


def random_pack(
    *,
    n_grains: int,
    radius_min_m: float,
    radius_max_m: float,
    confining_stress_Pa: float,
    effective_modulus_Pa: float,
    seed: int,
    aspect: float = 1.0,
    force_tol: float = 1e-6,
) -> RandomPacking:
    """A random pack of ``n_grains`` disks, radii uniform in [radius_min_m, radius_max_m]
    from ``numpy.random.default_rng(seed)``, compressed by four rigid frictionless
    walls to ``confining_stress_Pa`` (σ') with the Hertz law of modulus
    ``effective_modulus_Pa`` (E*), in equilibrium to ``force_tol`` × the mean contact
    force on every non-rattler.  ``aspect`` is the initial Lx/Ly.  SI throughout.

    Raises CaseError on a bad input, MechanicsDidNotConverge if the procedure does not
    reach its tolerances."""
    _validate(
        n_grains, radius_min_m, radius_max_m, confining_stress_Pa, effective_modulus_Pa,
        seed, aspect, force_tol,
    )  # fmt: skip
    n = int(n_grains)
    sigma, e_star = float(confining_stress_Pa), float(effective_modulus_Pa)
    rng = np.random.default_rng(int(seed))
    radii = rng.uniform(float(radius_min_m), float(radius_max_m), n)
    thickness = 2.0 * float(radius_max_m)
    # dimensionless: lengths in a_ref, forces in σ'·T·a_ref (the pressure term is Lx·Ly)
    a_ref = 0.5 * (float(radius_min_m) + float(radius_max_m))
    c = (4.0 / 3.0) * e_star * a_ref**2 / (sigma * thickness * a_ref)
    r_dl = radii / a_ref
    area = float(np.pi * np.sum(r_dl**2)) / LOOSE_PACKING_FRACTION
    box0 = np.array([math.sqrt(area * aspect), math.sqrt(area / aspect)])
    try:
        x0, box0 = _relax.loose_placement(rng, r_dl, box0)
        relaxed = _relax.relax(r_dl, c, box0, x0, tol=float(force_tol))
    except RuntimeError as err:
        raise MechanicsDidNotConverge(f"random_pack (seed {seed}, {n} grains): {err}") from err
    pack = _packing(relaxed, radii, a_ref, thickness, e_star, {
        "n_grains": n, "radius_min_m": float(radius_min_m), "radius_max_m": float(radius_max_m),
        "confining_stress_Pa": sigma, "effective_modulus_Pa": e_star, "seed": int(seed),
        "aspect": float(aspect), "force_tol": float(force_tol),
    })  # fmt: skip
    # the tolerances, checked once more on the SI pack the caller gets
    worst = max(abs(s / sigma - 1.0) for s in pack.wall_stress_Pa.values())
    if worst > STRESS_TOL or not pack.max_unbalanced_N < force_tol * pack.mean_contact_force_N:
        raise MechanicsDidNotConverge(
            f"random_pack (seed {seed}, {n} grains): wall stress off σ' by {worst:.3g} "
            f"(allowed {STRESS_TOL:g}), max unbalanced force {pack.max_unbalanced_N:.3g} N "
            f"(allowed {force_tol * pack.mean_contact_force_N:.3g} N)"
        )
    return pack


def _packing(
    relaxed: _relax.Relaxed,
    radii: FloatArray,
    a_ref: float,
    thickness: float,
    e_star: float,
    inputs: dict,
) -> RandomPacking:
    """The SI packing of a relaxed dimensionless one; forces recomputed in SI."""
    x = relaxed.x * a_ref
    lx, ly = (float(v) for v in relaxed.box * a_ref)
    n = radii.shape[0]
    pairs = _enthalpy.candidate_pairs(x, radii, 0.0)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    delta = _enthalpy.pair_overlaps(x, radii, pairs)
    on = delta > 0
    contacts, overlaps = pairs[on], delta[on]
    forces = hertz_pair_forces(overlaps, radii[contacts[:, 0]], radii[contacts[:, 1]], e_star)
    w = _enthalpy.wall_overlaps(x, radii, np.array([lx, ly]))
    walls: dict[str, WallContacts] = {}
    stress: dict[str, float] = {}
    for k, name in enumerate(WALLS):
        g = np.flatnonzero(w[:, k] > 0)
        f = hertz_wall_forces(w[g, k], radii[g], e_star)
        walls[name] = WallContacts(grains=g.astype(np.int64), overlaps_m=w[g, k], forces_N=f)
        length = ly if name in ("left", "right") else lx
        stress[name] = float(np.sum(f)) / (length * thickness)
    rattler = relaxed.rattler.copy()
    live = n - int(np.count_nonzero(rattler))
    n_wall = sum(wc.grains.size for wc in walls.values())
    net = net_forces(x, radii, (lx, ly), contacts, e_star)
    unbalanced = float(np.max(np.linalg.norm(net[~rattler], axis=1), initial=0.0))
    return RandomPacking(
        positions=x,
        radii=radii,
        box=(lx, ly),
        thickness_m=thickness,
        contacts=contacts,
        overlaps=overlaps,
        contact_forces=forces,
        wall_contacts=walls,
        wall_stress_Pa=stress,
        packing_fraction=float(np.pi * np.sum(radii**2) / (lx * ly)),
        coordination=2.0 * contacts.shape[0] / live if live else 0.0,
        coordination_with_walls=(2.0 * contacts.shape[0] + n_wall) / live if live else 0.0,
        rattlers=rattler,
        mean_contact_force_N=float(np.mean(forces)) if forces.size else 0.0,
        max_unbalanced_N=unbalanced,
        iterations=relaxed.lbfgs_iterations + relaxed.newton_iterations,
        newton_iterations=relaxed.newton_iterations,
        **inputs,
    )


def random_pack_cells(packing: RandomPacking, domain: str):
    """The :class:`~hmpnm.packs.pack.Pack` of a random packing and its cells: the
    regular (radius-weighted) triangulation of the centres, boundary slivers peeled.
    Rattlers carry no load and are held where they are (a free grain with no contact
    has no equilibrium under a fluid force)."""
    from .cells import cells_from_triangles
    from .pack import BOTTOM, LEFT, RIGHT, TOP, Pack, frozen_info
    from .triangulation import boundary_slivers, triangulate

    x, r = packing.positions, packing.radii
    tri = triangulate(x, r, weighted=True).triangles
    tri = tri[~boundary_slivers(x, tri, radii=r)]
    walls = np.zeros(x.shape[0], dtype=np.int64)
    for name, tag in (("left", LEFT), ("right", RIGHT), ("bottom", BOTTOM), ("top", TOP)):
        walls[packing.wall_contacts[name].grains] |= tag
    pack = Pack(
        kind="random",
        domain=domain,
        positions=x,
        radii=r,
        walls=walls,
        thickness_m=packing.thickness_m,
        box=(0.0, 0.0, float(packing.box[0]), float(packing.box[1])),
        held_extra=packing.rattlers.copy(),
        info=frozen_info(
            packing_fraction=packing.packing_fraction,
            coordination=packing.coordination,
            coordination_with_walls=packing.coordination_with_walls,
            rattlers=int(packing.rattlers.sum()),
            wall_stress_Pa=dict(packing.wall_stress_Pa),
            max_unbalanced_N=packing.max_unbalanced_N,
            mean_contact_force_N=packing.mean_contact_force_N,
            # grains in no pore cell (hidden by the regular triangulation, or left
            # outside by the peeled slivers): no fluid force reaches them
            grains_outside_cells=int(x.shape[0] - np.unique(tri).size),
        ),
    )
    return pack, cells_from_triangles(tri)
