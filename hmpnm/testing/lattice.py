"""The landed square-lattice builder, kept as the oracle of the pack-derived path
(:func:`hmpnm.network.lattice` must give the same arrays, bit for bit)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..errors import CaseError
from ..network import Network
from ..physics.pore import pore_volume

FloatArray = NDArray[np.float64]


def draw_radii(n_throats: int, grain_radius: float, disorder: float, seed: int) -> FloatArray:
    """Throat radii r0 ~ Uniform[(1−λ)a/2, (1+λ)a/2] from a seeded Generator, m."""
    rng = np.random.default_rng(seed)
    mean = grain_radius / 2.0
    return mean * (1.0 + disorder * (2.0 * rng.random(n_throats) - 1.0))


def landed_lattice(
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
