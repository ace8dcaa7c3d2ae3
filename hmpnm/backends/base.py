"""The mechanics backend protocol: what the coupling loop may ask of a grain pack.

A backend is used as a context manager::

    with get("spring")() as pack:
        pack.build(spec)
        pack.apply_forces(forces)   # (Nq, 2) N, the fluid forces on the grains
        info = pack.solve()         # relax to quasi-static equilibrium
        x = pack.positions()        # (Nq, 2) m, in the network's grain order

Positions come back in the order of the spec's grains; no backend renumbers.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ..errors import BackendError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, kw_only=True, eq=False)
class PackSpec:
    """A grain pack (MODEL.md §4–5, §12), SI units."""

    n: int
    """The case size: pores per side of the square lattice ((n+1)² grains, index
    J·(n+1) + I); about (n+1)² grains on any other pack."""
    domain: str
    radius: float
    """Grain radius a (the mean ā of a polydisperse pack), m."""
    effective_modulus: float
    """E*, Pa."""
    poisson_ratio: float
    friction_coefficient: float
    confining_force: float
    """F0 = 4a²σ', the contact force of the initial state, N."""
    initial_overlap: float
    """h0, the Hertz overlap under F0, m."""
    positions: FloatArray
    """(Nq, 2) initial grain centres, m."""
    fixed: NDArray[np.bool_]
    """(Nq, 2) True where a grain's x / y is held."""
    contacts: NDArray[np.int64]
    """(Nc, 2) the grain pairs in contact in the initial state: on the square lattice
    its 4-neighbour pairs (lower/left grain first), on any pack the pairs that
    overlap (smaller index first)."""
    contact_axis: NDArray[np.int64] | None
    """(Nc,) 0 for a pair along x, 1 along y; None off the square lattice."""
    radii: FloatArray | None = None
    """(Nq,) grain radii, m (None: every grain has :attr:`radius`)."""
    kind: str = "square"
    """The pack generator ("square", "hexagonal", "random")."""
    thickness: float | None = None
    """Cell thickness T, m (None: 2a)."""
    dem: Any = None
    """DEM numerics (a :class:`hmpnm.case.DemSettings`), for the DEM backends."""
    seed: int = 0
    box: tuple[float, float, float, float] | None = None
    """(x_min, y_min, x_max, y_max), m: the box whose sides are rigid frictionless
    walls for the grains' free DOFs (None: none, the square lattice, whose supports
    stand for them)."""

    @property
    def n_particles(self) -> int:
        return self.positions.shape[0]

    @property
    def grain_radii(self) -> FloatArray:
        """(Nq,) grain radii, m."""
        if self.radii is None:
            return np.full(self.n_particles, self.radius)
        return self.radii

    @property
    def is_lattice(self) -> bool:
        """True on the square lattice (the spring backend's row and column chains)."""
        return self.contact_axis is not None


@dataclass(frozen=True, kw_only=True)
class SolveInfo:
    """What one relaxation did."""

    converged: bool
    iterations: int
    """Newton iterations (spring) or DEM steps."""
    residual: float
    """Largest unbalanced force left, N (spring) or unbalanced-force ratio (DEM)."""
    open_contacts: int
    """Lattice contacts carrying no force (opened)."""
    fractured: bool
    """Some contact has opened: the pack has split there."""
    rearranged: bool = False
    """Contacts were lost or gained beyond the lattice, or positions jumped (DEM)."""
    unstable: bool = False
    """The equilibrium reached is not stable: the tangent stiffness on the free DOFs
    is not positive definite (backend "contact"; the frictionless lattice's buckling)."""
    wall_s: float = 0.0
    details: dict = field(default_factory=dict)


@dataclass(frozen=True, kw_only=True)
class InputFile:
    """One file of a standalone engine input: its role ("script", "deck", "data",
    "forces"), file name and text."""

    role: str
    name: str
    text: str


class Backend(abc.ABC):
    """Base class of the mechanics backends (see the module docstring)."""

    name: ClassVar[str] = "abstract"
    #: Whether the backend moves grains at all (False for "rigid").
    deformable: ClassVar[bool] = True
    #: Filling events between mechanics solves when the case does not say.
    default_coupling_every: ClassVar[int] = 1
    #: Whether its contacts follow grains past their initial neighbours (contact
    #: re-detects them; the DEM engines do by construction): with a network that
    #: follows too, a run drops the grain-travel validity limits (False for "spring",
    #: whose chains are the initial lattice's).
    follows_grains: ClassVar[bool] = True
    #: The keyword options the backend reads; any other is refused (None: not checked,
    #: for a backend that does not say).
    option_names: ClassVar[frozenset[str] | None] = None

    def __init__(self, **options: Any) -> None:
        known = self.option_names
        unknown = [] if known is None else sorted(set(options) - known)
        if unknown:
            allowed = ", ".join(sorted(known or ())) or "none"
            raise BackendError(
                f"{self.name}: unknown option {', '.join(map(repr, unknown))}: allowed {allowed}"
            )
        self.options = options
        self.spec: PackSpec | None = None
        #: Set by a coupling loop whose network follows the grains: a solve whose
        #: grains keep moving may then return as they stand (``details["provisional"]``,
        #: not converged), for the loop to refresh the fluid forces on the moved grains
        #: and solve again.  A backend that cannot stop there ignores it.
        self.provisional_ok = False

    def _flag(self, name: str, default: bool) -> bool:
        """The on/off option ``name``: True or False only (a string such as "no" would
        read as on), else BackendError naming it and the allowed values."""
        value = self.options.get(name, default)
        if not isinstance(value, (bool, np.bool_)):
            raise BackendError(f"{self.name}: {name} = {value!r}: allowed True | False")
        return bool(value)

    def solver_settings(self) -> dict[str, Any]:
        """Settings the backend chose itself that change its results (summary.json's
        ``solver``); none by default."""
        return {}

    @classmethod
    def resolved_options(cls, options: dict[str, Any]) -> dict[str, Any]:
        """``options`` with the result-changing defaults this install decides filled
        in (a sweep row's input hash covers them)."""
        return dict(options)

    @classmethod
    def available(cls) -> bool:
        """True if this backend's engine is installed here."""
        return True

    @classmethod
    def refuses_pack(cls, kind: str) -> str | None:
        """Why this backend cannot run on a pack of generator ``kind`` (one line), or
        None: every pack by default."""
        return None

    @classmethod
    def unavailable_reason(cls) -> str:
        return ""

    @abc.abstractmethod
    def build(self, spec: PackSpec) -> None:
        """Create the pack in its initial, confined equilibrium."""

    @abc.abstractmethod
    def apply_forces(self, forces: FloatArray) -> None:
        """Set the external (fluid) force on every grain, N, shape (Nq, 2)."""

    @abc.abstractmethod
    def solve(self) -> SolveInfo:
        """Relax to quasi-static equilibrium under the current forces."""

    @abc.abstractmethod
    def positions(self) -> FloatArray:
        """Grain centres, m, shape (Nq, 2), in the spec's order."""

    def predict_motion(self, dforces: FloatArray) -> FloatArray | None:
        """The grains' displacement change, m (Nq, 2), that a change ``dforces`` of the
        fluid forces (N, (Nq, 2)) would cause from the last solve's equilibrium, on its
        tangent; None where the backend cannot tell (the default)."""
        return None

    @classmethod
    def standalone_files(
        cls,
        spec: PackSpec,
        *,
        case_id: str,
        forces: FloatArray,
        forces_note: str,
        steps: int,
    ) -> list[InputFile]:
        """The files of a standalone input for this backend's engine that relaxes
        ``spec`` under ``forces`` (N, (Nq, 2)) for ``steps`` steps; engines that have
        none (rigid, spring) raise BackendError."""
        raise BackendError(f"backend {cls.name!r} has no standalone input")

    def close(self) -> None:  # noqa: B027 - a no-op unless the engine holds resources
        """Free the engine (worker process, library handle)."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _require_spec(self) -> PackSpec:
        if self.spec is None:
            raise BackendError(f"{self.name}: build() the pack first")
        return self.spec

    @staticmethod
    def _check_forces(forces: FloatArray, spec: PackSpec) -> FloatArray:
        f = np.asarray(forces, dtype=float)
        if f.shape != (spec.n_particles, 2):
            raise BackendError(f"forces: expected shape ({spec.n_particles}, 2), got {f.shape}")
        if not np.all(np.isfinite(f)):
            raise BackendError("forces: every force must be finite")
        return f


def pack_spec(network, case) -> PackSpec:
    """The grain pack of a case on its network (MODEL.md §4–5, §12)."""
    from ..physics.contact import confining_contact_force, initial_contraction

    g = case.grains
    pack = getattr(network, "pack", None)
    if pack is None or getattr(network, "is_lattice", True):
        m = network.n + 1
        gidx = np.arange(m * m).reshape(m, m)
        pairs_x = np.column_stack([gidx[:, :-1].ravel(), gidx[:, 1:].ravel()])
        pairs_y = np.column_stack([gidx[:-1, :].ravel(), gidx[1:, :].ravel()])
        contacts = np.vstack([pairs_x, pairs_y]).astype(np.int64)
        axis = np.r_[np.zeros(len(pairs_x), dtype=np.int64), np.ones(len(pairs_y), dtype=np.int64)]
        radius = g.radius_m
        overlap = initial_contraction(g.radius_m, g.effective_modulus_Pa, g.confining_stress_Pa)
        radii, thickness, kind, box = None, None, "square", None
    else:
        contacts = overlapping_pairs(network.particle_coords, pack.radii)
        axis = None
        radius = pack.mean_radius
        radii, thickness, kind = pack.radii.copy(), pack.thickness_m, pack.kind
        box = tuple(float(v) for v in pack.box)
        x, r = network.particle_coords, pack.radii
        gaps = (
            r[contacts[:, 0]]
            + r[contacts[:, 1]]
            - np.hypot(*(x[contacts[:, 1]] - x[contacts[:, 0]]).T)
        )
        overlap = float(gaps.mean()) if len(gaps) else 0.0
    return PackSpec(
        n=network.n,
        domain=network.domain,
        radius=radius,
        effective_modulus=g.effective_modulus_Pa,
        poisson_ratio=g.poisson_ratio,
        friction_coefficient=g.friction_coefficient,
        confining_force=confining_contact_force(radius, g.confining_stress_Pa),
        initial_overlap=overlap,
        positions=network.particle_coords.copy(),
        fixed=network.particle_fixed.copy(),
        contacts=contacts,
        contact_axis=axis,
        radii=radii,
        kind=kind,
        thickness=thickness,
        dem=case.dem,
        seed=case.network.seed,
        box=box,
    )


def overlapping_pairs(positions: FloatArray, radii: FloatArray) -> NDArray[np.int64]:
    """(Nc, 2) the grain pairs whose centres are closer than the sum of their radii,
    smaller index first, sorted."""
    from scipy.spatial import cKDTree

    x = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    pairs = cKDTree(x).query_pairs(2.0 * float(r.max()), output_type="ndarray").astype(np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    keep = np.hypot(*(x[j] - x[i]).T) < r[i] + r[j]
    pairs = np.sort(pairs[keep], axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
