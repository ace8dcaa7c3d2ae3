"""The geometry that follows the grains: throat radii, pore volumes, carried events."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..network import Network
from ..packs.geometry import cell_volumes
from ..physics.forces import throat_radius_rule
from ..physics.pore import MIN_VOLUME_FRACTION, moving_volume_rule

FloatArray = NDArray[np.float64]

#: Floor of the throat radius under compression, as a fraction of the mean radius a/2.
MIN_RADIUS_FRACTION = 0.01


def volume_rule(network: Network, x0: NDArray[np.float64]) -> Callable:
    """Pore volumes that follow the grains, x (Nq, 2) m → (Np,) m³: the lattice's mirrored
    quadrilaterals (:func:`~hmpnm.physics.pore.moving_pore_volumes`, compiled:
    :func:`~hmpnm.physics.pore.moving_volume_rule`), or on any pack
    V = max(V0 + s·(Vc(x) − Vc(x0)), floor·V0) with Vc the cells' void volumes and s
    the pores' shares (1 but on a rebuilt lattice's mirror lines)."""
    if network.is_lattice:
        return moving_volume_rule(
            x0, network.pore_particles, network.pore_volume, network.pore_share,
            network.grain_radius, network.mirror_lines,
        )  # fmt: skip
    pack, cells, share = network.pack, network.cells, network.pore_share
    vc0 = cell_volumes(x0, pack.radii, cells, pack.thickness_m)
    v0 = network.pore_volume
    return lambda x: np.maximum(
        v0 + share * (cell_volumes(x, pack.radii, cells, pack.thickness_m) - vc0),
        MIN_VOLUME_FRACTION * v0,
    )


def radius_rule(network: Network, x_ref: FloatArray, r0: FloatArray, r_min: float) -> Callable:
    """The network's throat radii as a function of the grain positions (m → m),
    :func:`~hmpnm.physics.forces.throat_radii` measured from ``x_ref``."""
    return throat_radius_rule(x_ref, network.throat_particles, network.throat_direction, r0, r_min)


def carried_events(new: Network, events: NDArray[np.int64], state, overlaps: tuple) -> NDArray:
    """Each invaded new pore's invasion event: that of the old pore it overlaps most
    (−1 elsewhere); ``overlaps`` the old and new cells' overlap areas."""
    ii, jj, aa = overlaps
    out = np.full(new.n_pores, -1, dtype=np.int64)
    best = np.zeros(new.n_pores)
    for i, j, a in zip(ii.tolist(), jj.tolist(), aa.tolist(), strict=True):
        if a > best[j]:
            best[j], out[j] = a, events[i]
    out[~state.invaded] = -1
    return out
