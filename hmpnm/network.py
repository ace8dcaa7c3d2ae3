"""The seeded square-lattice pore network and its grain pack (MODEL.md §1, §4).

Indexing (the same everywhere in hmpnm, never renumbered by a backend):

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

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .errors import CaseError
from .physics.contact import initial_contraction
from .physics.pore import pore_volume

if TYPE_CHECKING:
    import scipy.sparse as sp

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True, eq=False)
class Network:
    """A lattice pore network with its grains; plain numpy arrays, SI units."""

    n: int
    domain: str
    grain_radius: float
    """a, m."""
    spacing: float
    """Lattice spacing d = 2a − h0, m."""
    pore_coords: FloatArray
    """(Np, 2) pore centres, m."""
    throat_conns: IntArray
    """(Nt, 2) pore indices; the first is the lower-left one."""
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
    """(Nt, 2) the grain pair flanking each throat (lower/left grain first)."""
    throat_axis: IntArray
    """(Nt,) 0 if the flanking pair lies along x (x-separation), 1 along y."""
    pore_particles: IntArray
    """(Np, 4) the corner grains of each pore: lower-left, lower-right, upper-left, upper-right."""
    particle_fixed: BoolArray = field(repr=False)
    """(Nq, 2) True where a grain's x (column 0) or y (column 1) is held."""
    pore_share: FloatArray = field(repr=False)
    """(Np,) the fraction of each pore's cell inside the domain: 1, or ½ / ¼ on the
    quarter domain's mirror lines (pore_volume is (8 − 4π/3) a³ × pore_share)."""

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
        """The lattice's side n·d, m (the domain size of the validity limits)."""
        return self.n * self.spacing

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
        if self.domain != "quarter":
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
    """Build the n × n lattice.

    spacing defaults to 2a (use :func:`from_case` for 2a − h0); throat_radius,
    if given, replaces the seeded draw.  throat_length is "spacing" (the
    pore-centre distance, the default) or "diameter" (2a).
    """
    if n < 2:
        raise CaseError(f"n = {n}: allowed range is [2, 2000]")
    if domain not in ("quarter", "full"):
        raise CaseError(f"domain = {domain!r}: must be 'quarter' or 'full'")
    if domain == "full" and n % 2 == 0:
        raise CaseError(f"n = {n}: the full domain needs an odd n (centre pore)")
    a = float(grain_radius)
    d = 2.0 * a if spacing is None else float(spacing)
    if not (0 < d <= 2.0 * a):
        raise CaseError(f"spacing = {d!r}: allowed range is (0, 2a] m")

    ii, jj = np.meshgrid(np.arange(n), np.arange(n))  # jj: row, ii: column
    pore_coords = np.column_stack([(ii.ravel() + 0.5) * d, (jj.ravel() + 0.5) * d])
    idx = np.arange(n * n).reshape(n, n)  # idx[j, i]

    h_left = idx[:, :-1].ravel()
    h_right = idx[:, 1:].ravel()
    v_low = idx[:-1, :].ravel()
    v_up = idx[1:, :].ravel()
    conns = np.column_stack([np.r_[h_left, v_low], np.r_[h_right, v_up]]).astype(np.int64)
    nt = conns.shape[0]
    nh = h_left.size

    m = n + 1
    gi, gj = np.meshgrid(np.arange(m), np.arange(m))
    particle_coords = np.column_stack([gi.ravel() * d, gj.ravel() * d]).astype(float)
    gidx = np.arange(m * m).reshape(m, m)  # gidx[J, I]

    # Horizontal throat (i, j)-(i+1, j): edge x = (i+1) d, grains (i+1, j) and (i+1, j+1).
    hi, hj = h_left % n, h_left // n
    h_pair = np.column_stack([gidx[hj, hi + 1], gidx[hj + 1, hi + 1]])
    # Vertical throat (i, j)-(i, j+1): edge y = (j+1) d, grains (i, j+1) and (i+1, j+1).
    vi, vj = v_low % n, v_low // n
    v_pair = np.column_stack([gidx[vj + 1, vi], gidx[vj + 1, vi + 1]])
    throat_particles = np.vstack([h_pair, v_pair]).astype(np.int64)
    throat_axis = np.r_[np.ones(nh, dtype=np.int64), np.zeros(nt - nh, dtype=np.int64)]

    pi_, pj_ = ii.ravel(), jj.ravel()
    pore_particles = np.column_stack(
        [gidx[pj_, pi_], gidx[pj_, pi_ + 1], gidx[pj_ + 1, pi_], gidx[pj_ + 1, pi_ + 1]]
    ).astype(np.int64)

    if throat_radius is None:
        r0 = draw_radii(nt, a, disorder, seed)
    else:
        r0 = np.asarray(throat_radius, dtype=float).copy()
        if r0.shape != (nt,):
            raise CaseError(f"throat_radius: expected shape ({nt},), got {r0.shape}")
        if not np.all(np.isfinite(r0)) or np.any(r0 <= 0):
            raise CaseError("throat_radius: every radius must be finite and > 0 m")

    if throat_length == "spacing":
        length = np.full(nt, d)
    elif throat_length == "diameter":
        length = np.full(nt, 2.0 * a)
    else:
        raise CaseError(f"throat_length = {throat_length!r}: must be 'spacing' or 'diameter'")

    share = np.ones(nt)
    pshare = np.ones(n * n)
    outlets = np.zeros(n * n, dtype=bool)
    fixed = np.zeros((m * m, 2), dtype=bool)
    if domain == "quarter":
        inlet = int(idx[n - 1, n - 1])
        outlets[idx[:, 0]] = True
        outlets[idx[0, :]] = True
        # Throats along the mirror lines: horizontal ones in the top row, vertical
        # ones in the right column.
        share[:nh][hj == n - 1] = 0.5
        share[nh:][vi == n - 1] = 0.5
        pshare[idx[n - 1, :]] *= 0.5
        pshare[idx[:, n - 1]] *= 0.5
        fixed[gidx[:, 0], :] = True  # left column fixed
        fixed[gidx[0, :], :] = True  # bottom row fixed
        fixed[gidx[m - 1, :], 1] = True  # top row: roller (no y motion)
        fixed[gidx[:, m - 1], 0] = True  # right column: roller (no x motion)
    else:
        c = (n - 1) // 2
        inlet = int(idx[c, c])
        outlets[idx[:, 0]] = outlets[idx[:, -1]] = True
        outlets[idx[0, :]] = outlets[idx[-1, :]] = True
        edge = np.zeros((m, m), dtype=bool)
        edge[0, :] = edge[-1, :] = edge[:, 0] = edge[:, -1] = True
        fixed[edge.ravel(), :] = True

    vol = pore_volume(a) * pshare
    return Network(
        n=n,
        domain=domain,
        grain_radius=a,
        spacing=d,
        pore_coords=pore_coords,
        throat_conns=conns,
        throat_radius=r0,
        throat_length=length,
        throat_share=share,
        pore_volume=vol,
        inlet=inlet,
        outlets=outlets,
        particle_coords=particle_coords,
        throat_particles=throat_particles,
        throat_axis=throat_axis,
        pore_particles=pore_particles,
        particle_fixed=fixed,
        pore_share=pshare,
    )


def from_case(case) -> Network:
    """The network of a case: its seeded radii and the spacing 2a − h0 of its grains."""
    g, net = case.grains, case.network
    h0 = initial_contraction(g.radius_m, g.effective_modulus_Pa, g.confining_stress_Pa)
    if not h0 < 2.0 * g.radius_m:
        raise CaseError(
            f"grains: the confining stress {g.confining_stress_Pa:g} Pa overlaps the grains by "
            f"h0 = {h0:g} m ≥ 2a; lower σ' or raise E*"
        )
    return lattice(
        net.n,
        grain_radius=g.radius_m,
        disorder=net.disorder,
        seed=net.seed,
        domain=net.domain,
        spacing=2.0 * g.radius_m - h0,
    )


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
