"""The seeded pore network derived from a grain pack (MODEL.md §1, §4, §12).

A network is built from a :class:`~hmpnm.packs.pack.Pack` and its cells
(:func:`from_pack`); :func:`lattice` is the paper's square lattice through that
path, :func:`from_case` any case's pack.  Indices are the network's pore, throat
and grain indices everywhere in hmpnm, never renumbered by a backend; on the
square lattice they are:

- pore ``(i, j)`` (column i, row j, 0-based, x to the right, y up) has index
  ``j * n + i`` and sits at ``((i + ½) d, (j + ½) d)``, d the lattice spacing;
- grain ``(I, J)``, ``0 ≤ I, J ≤ n``, has index ``J * (n + 1) + I`` at ``(I d, J d)``;
- throats: first the horizontal ones, ``(i, j)–(i+1, j)`` with index
  ``j * (n − 1) + i``, then the vertical ones ``(i, j)–(i, j+1)``.

A horizontal throat passes through the gap between the two grains stacked
vertically on the cell edge the two pores share, so its aperture follows that
pair's y-separation; a vertical throat follows its grain pair's x-separation.

Quarter domain: inlet at the top-right pore; the left column and bottom row
are outlets.  Its top and right edges are mirror lines of the full radial
problem, which pass through the centres of the pores on them: those pores are
half pores (the corner a quarter) and the throats running along the mirror
lines are half throats (half conductance).  With that, a λ = 0 quarter run is
exactly one quadrant of the full-domain run.  Full domain: inlet at the centre
pore (odd n), outlets on all four edges.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .errors import CaseError
from .packs.cells import Cells
from .packs.geometry import cell_volumes, force_map, polygon_centroids
from .packs.hexagonal import hexagonal_pack
from .packs.pack import BOTTOM, LEFT, RIGHT, TOP, Pack, wall_pores
from .packs.square import square_pack
from .physics.contact import hertz_overlap, initial_contraction
from .physics.pore import pore_volume

if TYPE_CHECKING:
    import scipy.sparse as sp

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Network:
    """A pore network with its grains; plain numpy arrays, SI units."""

    n: int
    """The case's size: n × n pores on the square lattice, about (n + 1)² grains on any pack."""
    domain: str
    grain_radius: float
    """a (the mean radius ā on a polydisperse pack), m."""
    spacing: float
    """Lattice spacing d = 2a − h0 (on any pack: the mean centre distance of its
    throats' grain pairs), m."""
    pore_coords: FloatArray
    """(Np, 2) pore centres, m."""
    throat_conns: IntArray
    """(Nt, 2) pore indices (on the square lattice the lower-left one first)."""
    throat_radius: FloatArray
    """(Nt,) initial throat radius r0, m."""
    throat_length: FloatArray
    """(Nt,) conduit length for the conductance, m."""
    throat_share: FloatArray
    """(Nt,) 1, or ½ for a throat running along a mirror line of the quarter domain."""
    pore_volume: FloatArray
    """(Np,) m³ (half / quarter on the quarter domain's mirror lines)."""
    inlet: int
    """Index of the injection pore."""
    outlets: BoolArray
    """(Np,) True where the pressure is held at 0."""
    particle_coords: FloatArray
    """(Nq, 2) initial grain centres, m."""
    throat_particles: IntArray
    """(Nt, 2) the grain pair flanking each throat (on the square lattice the lower/left
    grain first, on any pack the smaller index)."""
    throat_axis: IntArray | None
    """(Nt,) 0 if the flanking pair lies along x (x-separation), 1 along y; square lattice only."""
    pore_particles: IntArray | None
    """(Np, 4) the corner grains of each pore: lower-left, lower-right, upper-left,
    upper-right; square lattice only (any pack: :attr:`cells`)."""
    particle_fixed: BoolArray = field(repr=False)
    """(Nq, 2) True where a grain's x (column 0) or y (column 1) is held."""
    pore_share: FloatArray = field(repr=False)
    """(Np,) the fraction of each pore's cell inside the domain: 1, or ½ / ¼ on the
    quarter domain's mirror lines (pore_volume is (8 − 4π/3) a³ × pore_share)."""
    pack: Pack | None = field(default=None, repr=False)
    """The grain pack the network was derived from."""
    cells: Cells | None = field(default=None, repr=False)
    """The pore polygons (counter-clockwise grain rings) and the throats' shared edges."""

    @property
    def n_pores(self) -> int:
        return self.pore_coords.shape[0]

    @property
    def n_throats(self) -> int:
        return self.throat_conns.shape[0]

    @property
    def n_particles(self) -> int:
        return self.particle_coords.shape[0]

    @property
    def side(self) -> float:
        """The box's width, m (n·d on the lattice): the domain size of the validity limits."""
        if self.pack is None:
            return self.n * self.spacing
        return self.pack.box[2] - self.pack.box[0]

    @property
    def is_lattice(self) -> bool:
        """True on the square lattice (the spring backend's chains need it)."""
        return self.throat_axis is not None

    @property
    def particle_radius(self) -> FloatArray:
        """(Nq,) grain radii, m."""
        if self.pack is None:
            return np.full(self.n_particles, self.grain_radius)
        return self.pack.radii

    @cached_property
    def throat_direction(self) -> FloatArray:
        """(Nt, 2) unit vector from a throat's first flanking grain to its second, in the
        initial pack (the direction whose separation opens the throat)."""
        x0 = self.particle_coords
        d = x0[self.throat_particles[:, 1]] - x0[self.throat_particles[:, 0]]
        return d / np.hypot(d[:, 0], d[:, 1])[:, None]

    @cached_property
    def force_map(self):
        """Sparse map pore pressures (Pa) → grain forces (N), ``(M @ p).reshape(2, -1).T``
        (:func:`hmpnm.packs.geometry.force_map`)."""
        if self.pack is None or self.cells is None:
            raise CaseError("network: built without a pack, it has no force map")
        return force_map(self.particle_coords, self.pack.radii, self.cells, self.pack.thickness_m)

    @cached_property
    def adjacency(self) -> tuple[IntArray, IntArray, IntArray]:
        """CSR maps pore → neighbour pores and pore → incident throats (same
        order): (indptr, neighbours, throats)."""
        conns, nt = self.throat_conns, self.n_throats
        src = np.r_[conns[:, 0], conns[:, 1]]
        dst = np.r_[conns[:, 1], conns[:, 0]]
        thr = np.r_[np.arange(nt), np.arange(nt)]
        order = np.lexsort((dst, src))
        src, dst, thr = src[order], dst[order], thr[order]
        indptr = np.zeros(self.n_pores + 1, dtype=np.int64)
        np.add.at(indptr, src + 1, 1)
        return np.cumsum(indptr), dst.astype(np.int64), thr.astype(np.int64)

    @cached_property
    def mirror_lines(self) -> tuple[tuple[int, BoolArray, float], ...]:
        """The quarter domain's mirror lines as (axis, pores they halve, line, m):
        the vertical one through the right column's pore centres (axis 0), the
        horizontal one through the top row's (axis 1); none on the full domain."""
        if self.domain != "quarter" or not self.is_lattice:
            return ()
        col = np.arange(self.n_pores) % self.n
        row = np.arange(self.n_pores) // self.n
        x_m, y_m = self.pore_coords[self.inlet]
        return ((0, col == self.n - 1, float(x_m)), (1, row == self.n - 1, float(y_m)))

    @cached_property
    def pressure_order(self) -> IntArray:
        """Fill-reducing ordering of the pressure matrix (outlets held), for solvers."""
        return fill_reducing_order(self.throat_conns, self.n_pores, self.outlets)


def draw_radii(n_throats: int, grain_radius: float, disorder: float, seed: int) -> FloatArray:
    """Throat radii r0 ~ Uniform[(1−λ)a/2, (1+λ)a/2] from a seeded Generator, m."""
    rng = np.random.default_rng(seed)
    mean = grain_radius / 2.0
    return mean * (1.0 + disorder * (2.0 * rng.random(n_throats) - 1.0))


def lattice(
    n: int,
    grain_radius: float = 1e-3,
    disorder: float = 0.3,
    seed: int = 0,
    domain: str = "quarter",
    spacing: float | None = None,
    throat_radius: FloatArray | None = None,
    throat_length: str = "spacing",
) -> Network:
    """Build the n × n lattice (:func:`~hmpnm.packs.square.square_pack` through
    :func:`from_pack`).

    spacing defaults to 2a (use :func:`from_case` for 2a − h0); throat_radius,
    if given, replaces the seeded draw.  throat_length is "spacing" (the
    pore-centre distance, the default) or "diameter" (2a).  The pore centres,
    throat lengths and pore volumes are the general rules' values in closed form
    (the paper's (8 − 4π/3) a³: the cell of the unstrained lattice) and the
    quarter domain's mirror lines halve the pores and throats on them.
    """
    from .case.schema import number_field  # n's range is the case schema's

    if n < (n_range := number_field("network", "n").range).lo:
        raise CaseError(f"n = {n}: allowed range is {n_range}")
    if domain not in ("quarter", "full"):
        raise CaseError(f"domain = {domain!r}: must be 'quarter' or 'full'")
    if domain == "full" and n % 2 == 0:
        raise CaseError(f"n = {n}: the full domain needs an odd n (centre pore)")
    a = float(grain_radius)
    d = 2.0 * a if spacing is None else float(spacing)
    if not (0 < d <= 2.0 * a):
        raise CaseError(f"spacing = {d!r}: allowed range is (0, 2a] m")
    pack, cells = square_pack(n, a, d, domain)
    nt = cells.n_throats
    if throat_length == "spacing":
        length = np.full(nt, d)
    elif throat_length == "diameter":
        length = np.full(nt, 2.0 * a)
    else:
        raise CaseError(f"throat_length = {throat_length!r}: must be 'spacing' or 'diameter'")
    ii, jj = np.meshgrid(np.arange(n), np.arange(n))  # jj: row, ii: column
    pore_coords = np.column_stack([(ii.ravel() + 0.5) * d, (jj.ravel() + 0.5) * d])
    share, pshare = np.ones(nt), np.ones(n * n)
    if domain == "quarter":
        # Throats along the mirror lines: horizontal ones in the top row, vertical
        # ones in the right column; the pores on them are halves (the corner a quarter).
        nh = n * (n - 1)
        idx = np.arange(n * n).reshape(n, n)
        h_left, v_low = idx[:, :-1].ravel(), idx[:-1, :].ravel()
        share[:nh][h_left // n == n - 1] = 0.5
        share[nh:][v_low % n == n - 1] = 0.5
        pshare[idx[n - 1, :]] *= 0.5
        pshare[idx[:, n - 1]] *= 0.5
    net = from_pack(
        pack,
        cells,
        disorder=disorder,
        seed=seed,
        throat_radius=throat_radius,
        pore_coords=pore_coords,
        throat_length=length,
        pore_volume=pore_volume(a) * pshare,
        throat_share=share,
        pore_share=pshare,
    )
    nh = n * (n - 1)
    pore_particles = np.column_stack(
        [cells.grains[0::4], cells.grains[1::4], cells.grains[3::4], cells.grains[2::4]]
    ).astype(np.int64)
    axis = np.r_[np.ones(nh, dtype=np.int64), np.zeros(nt - nh, dtype=np.int64)]
    return replace(net, throat_axis=axis, pore_particles=pore_particles)


def _size(pack: Pack) -> int:
    """The case size n of a pack: the lattice's, else the n of (n + 1)² ≈ its grains."""
    if pack.lattice_n is not None:
        return pack.lattice_n
    return max(2, round(float(np.sqrt(pack.n_grains))) - 1)


#: The walls whose pores are outlets, per domain.
OUTLET_WALLS = {"quarter": (LEFT, BOTTOM), "full": (LEFT, RIGHT, BOTTOM, TOP)}


def from_pack(
    pack: Pack,
    cells: Cells,
    *,
    disorder: float,
    seed: int,
    throat_radius: FloatArray | None = None,
    pore_coords: FloatArray | None = None,
    throat_length: FloatArray | None = None,
    pore_volume: FloatArray | None = None,
    throat_share: FloatArray | None = None,
    pore_share: FloatArray | None = None,
    n: int | None = None,
) -> Network:
    """The network of a pack (MODEL.md §12): one pore per cell, one throat per shared
    edge, flanked by that edge's grain pair.

    Initial throat radius r0 = ξ·(a_i + a_j)/4 + max(g0, 0)/2, ξ = 1 + λ(2u − 1)
    seeded (g0 the pair's surface gap; the lattice's a/2·ξ), drawn in throat order;
    pore centres the cells' area centroids; throat length the distance between the
    two pore centres; pore volumes :func:`~hmpnm.packs.geometry.cell_volumes`.  The
    inlet is the pore nearest the box's top-right corner (quarter) or its centre
    (full); outlets are the pores with an edge whose two grains rest on an outlet
    wall (left and bottom on the quarter domain, any on the full one), or a boundary
    edge of two grains within a_max of it (:func:`~hmpnm.packs.pack.wall_pores`).  The keyword
    arrays replace a general rule by a generator's closed form of it.
    """
    x = pack.positions
    rad = pack.radii
    nt, npores = cells.n_throats, cells.n_pores
    tg = cells.throat_grains
    if throat_radius is None:
        rng = np.random.default_rng(seed)
        xi = 1.0 + disorder * (2.0 * rng.random(nt) - 1.0)
        gap = np.hypot(*(x[tg[:, 1]] - x[tg[:, 0]]).T) - rad[tg[:, 0]] - rad[tg[:, 1]]
        r0 = (rad[tg[:, 0]] + rad[tg[:, 1]]) / 4.0 * xi + np.maximum(gap, 0.0) / 2.0
    else:
        r0 = np.asarray(throat_radius, dtype=float).copy()
        if r0.shape != (nt,):
            raise CaseError(f"throat_radius: expected shape ({nt},), got {r0.shape}")
        if not np.all(np.isfinite(r0)) or np.any(r0 <= 0):
            raise CaseError("throat_radius: every radius must be finite and > 0 m")
    centres = polygon_centroids(x, cells) if pore_coords is None else pore_coords
    tp = cells.throat_pores
    if throat_length is None:
        throat_length = np.hypot(*(centres[tp[:, 1]] - centres[tp[:, 0]]).T)
    if pore_volume is None:
        pore_volume = cell_volumes(x, rad, cells, pack.thickness_m)
        if not np.all(pore_volume > 0):
            raise CaseError(
                f"network: {int(np.sum(pore_volume <= 0))} pore cell(s) of the {pack.kind} "
                "pack have no void volume"
            )
    outlets = np.zeros(npores, dtype=bool)
    for wall in OUTLET_WALLS[pack.domain]:
        outlets |= wall_pores(pack, cells, wall)
    x0, y0, x1, y1 = pack.box
    target = (x1, y1) if pack.domain == "quarter" else (0.5 * (x0 + x1), 0.5 * (y0 + y1))
    inlet = int(np.argmin(np.hypot(centres[:, 0] - target[0], centres[:, 1] - target[1])))
    spacing = (
        float(np.mean(np.hypot(*(x[tg[:, 1]] - x[tg[:, 0]]).T))) if nt else 2.0 * pack.mean_radius
    )
    return Network(
        n=_size(pack) if n is None else int(n),
        domain=pack.domain,
        grain_radius=pack.mean_radius,
        spacing=spacing if pack.kind != "square" else float(x[1, 0] - x[0, 0]),
        pore_coords=centres,
        throat_conns=tp.astype(np.int64),
        throat_radius=r0,
        throat_length=np.asarray(throat_length, dtype=float),
        throat_share=np.ones(nt) if throat_share is None else throat_share,
        pore_volume=np.asarray(pore_volume, dtype=float),
        inlet=inlet,
        outlets=outlets,
        particle_coords=x.copy(),
        throat_particles=tg.astype(np.int64),
        throat_axis=None,
        pore_particles=None,
        particle_fixed=pack.held,
        pore_share=np.ones(npores) if pore_share is None else pore_share,
        pack=pack,
        cells=cells,
    )


def from_case(case) -> Network:
    """A case's network: its pack (``[network] pack``) confined, the seeded throat radii."""
    g, net = case.grains, case.network
    a = g.radius_m
    h0 = initial_contraction(a, g.effective_modulus_Pa, g.confining_stress_Pa)
    if not h0 < 2.0 * a:
        raise CaseError(
            f"grains: the confining stress {g.confining_stress_Pa:g} Pa overlaps the grains by "
            f"h0 = {h0:g} m ≥ 2a; lower σ' or raise E*"
        )
    if net.pack == "square":
        return lattice(
            net.n,
            grain_radius=a,
            disorder=net.disorder,
            seed=net.seed,
            domain=net.domain,
            spacing=2.0 * a - h0,
        )
    if net.pack == "hexagonal":
        pack, cells = hexagonal_pack(
            net.n + 1, _odd(net.n + 1), a, hexagonal_spacing(case), net.domain
        )
    else:
        from .packs.random import random_pack, random_pack_cells  # numba: on first use

        pack, cells = random_pack_cells(
            random_pack(
                n_grains=(net.n + 1) ** 2,
                radius_min_m=net.radius_min_fraction * a,
                radius_max_m=net.radius_max_fraction * a,
                confining_stress_Pa=g.confining_stress_Pa,
                effective_modulus_Pa=g.effective_modulus_Pa,
                seed=net.pack_seed,
            ),
            net.domain,
        )
    return from_pack(pack, cells, disorder=net.disorder, seed=net.seed, n=net.n)


def rebuild(
    network: Network, positions: FloatArray, throat_radius: FloatArray, *, disorder: float, seed
) -> Network:
    """The network of ``network``'s pack with its grains at ``positions`` (issue 22).

    Cells: :func:`~hmpnm.packs.retriangulate.current_cells`.  A throat whose grain
    pair flanked one before keeps that throat's current radius ``throat_radius`` as
    its r0 (the reference state is now ``positions``); a new one takes §12's rule on
    the pair's current gap, ξ drawn from ``seed`` (e.g. [case seed, rebuild count]).
    A pore whose ring and corner grains are unchanged keeps its centre, volume and
    share (new: ``mirror_shares``, ``rebuilt_volumes``), a throat between two such pores its length
    and share: a rebuild of an unchanged pack gives the same network, bit for bit."""
    from .packs import retriangulate as rt

    old, x = network.pack, np.asarray(positions, dtype=float)
    cells = rt.current_cells(old, x, network.cells if old.kind == "square" else None)
    kw = dict(disorder=disorder, seed=seed, pore_volume=rt.rebuilt_volumes(old, cells, x))
    net = from_pack(replace(old, positions=x.copy()), cells, **kw)
    key = lambda c, k: tuple(c.grains[c.indptr[k] : c.indptr[k + 1]].tolist())  # noqa: E731
    was = {key(network.cells, k): k for k in range(network.n_pores)}
    still = np.all(x == network.particle_coords, axis=1)
    keep = np.array([was.get(key(cells, k), -1) for k in range(cells.n_pores)], dtype=np.int64)
    pshare, tshare = rt.mirror_shares(old, cells, x)  # a new cell's or throat's share
    share = np.where(keep >= 0, network.pore_share[keep], pshare)
    vol = net.pore_volume * share
    coords = net.pore_coords.copy()
    same = keep >= 0
    same[same] = [bool(np.all(still[cells.grains[cells.indptr[k] : cells.indptr[k + 1]]]))
                  for k in np.flatnonzero(same)]  # fmt: skip
    vol[same], coords[same] = network.pore_volume[keep[same]], network.pore_coords[keep[same]]
    pair = {tuple(sorted(p)): t for t, p in enumerate(network.throat_particles.tolist())}
    t_old = np.array([pair.get(tuple(sorted(p)), -1) for p in cells.throat_grains.tolist()], int)
    r0 = np.where(t_old >= 0, np.asarray(throat_radius, dtype=float)[t_old], net.throat_radius)
    tp = cells.throat_pores
    t_keep = (t_old >= 0) & same[tp[:, 0]] & same[tp[:, 1]]
    length = net.throat_length.copy()
    length[t_keep] = network.throat_length[t_old[t_keep]]
    tshare[t_old >= 0] = network.throat_share[t_old[t_old >= 0]]
    axis, corners = rt.lattice_arrays(cells, network.n) if old.kind == "square" else (None, None)
    return replace(
        net, pore_coords=coords, pore_volume=vol, pore_share=share, throat_radius=r0,
        throat_length=length, throat_share=tshare, n=network.n, spacing=network.spacing,
        throat_axis=axis, pore_particles=corners,
    )  # fmt: skip


def _odd(k: int) -> int:
    return k if k % 2 else k + 1


def hexagonal_spacing(case) -> float:
    """Centre spacing of a hexagonal pack under σ', m: each contact carries
    F = σ'·d·T/√3 (the Cauchy stress of a triangular lattice of spacing d, cell
    thickness T = 2a) at its Hertz overlap h, d = 2a − h."""
    g = case.grains
    a, t = g.radius_m, 2.0 * g.radius_m
    d = 2.0 * a
    for _ in range(60):
        f = g.confining_stress_Pa * d * t / np.sqrt(3.0)
        d_new = 2.0 * a - float(hertz_overlap(f, g.effective_modulus_Pa, a))
        if abs(d_new - d) <= 1e-15 * a:
            return d_new
        d = d_new
    return d


def laplacian(
    conns: NDArray[np.int64],
    conductance: FloatArray,
    n_pores: int,
    dirichlet: NDArray[np.bool_],
    ground: FloatArray | None = None,
) -> sp.csc_matrix:
    """Symmetric pressure matrix: Laplacian of ``conductance`` with identity rows
    (and zero columns) at Dirichlet pores, plus ``ground`` on the diagonal."""
    import scipy.sparse as sp

    i, j = conns[:, 0], conns[:, 1]
    g = np.asarray(conductance, dtype=float)
    keep_i = ~dirichlet[i]
    keep_j = ~dirichlet[j]
    both = keep_i & keep_j
    diag = np.zeros(n_pores)
    np.add.at(diag, i[keep_i], g[keep_i])
    np.add.at(diag, j[keep_j], g[keep_j])
    if ground is not None:
        diag += np.where(dirichlet, 0.0, ground)
    diag[dirichlet] = 1.0
    rows = np.r_[i[both], j[both], np.arange(n_pores)]
    cols = np.r_[j[both], i[both], np.arange(n_pores)]
    vals = np.r_[-g[both], -g[both], diag]
    return sp.csc_matrix((vals, (rows, cols)), shape=(n_pores, n_pores))


def fill_reducing_order(
    conns: NDArray[np.int64], n_pores: int, dirichlet: NDArray[np.bool_]
) -> NDArray[np.int64]:
    """A minimum-degree ordering of the lattice's pressure matrix (SuperLU's MMD)."""
    import scipy.sparse.linalg as spla

    full = laplacian(conns, np.ones(len(conns)), n_pores, dirichlet)
    lu = spla.splu(full, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})
    return np.argsort(np.asarray(lu.perm_c, dtype=np.int64))
