"""Single-phase flow on the pore network: pressures, throat flows, permeability (SI)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from ..errors import CaseError
from ..network import Network, laplacian
from ..packs.pack import LEFT, RIGHT, wall_pores
from ..physics.pore import conductance

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SinglePhase:
    """A single-phase solution: pore pressures (Pa) and throat flows (m³/s, from
    the throat's first pore to its second)."""

    pressure: FloatArray
    throat_flow: FloatArray
    conductance: FloatArray


def throat_conductance(network: Network, viscosity: float, radius: FloatArray | None = None):
    """Conductance of every throat for one fluid, with the mirror-line shares, m³/(s·Pa)."""
    r = network.throat_radius if radius is None else radius
    return network.throat_share * conductance(r, network.throat_length, viscosity)


def _solve_held(
    conns: NDArray[np.int64], g: FloatArray, held: NDArray[np.bool_], b: FloatArray
) -> FloatArray:
    """Pore pressures of the Laplacian with conductances g: b holds the injected flow
    (m³/s) at free pores and the pressure (Pa) at ``held`` ones."""
    b = b.copy()
    i, j = conns.T
    # Move the held pressures to the right-hand side of their free neighbours.
    for a_, c_ in ((i, j), (j, i)):
        hit = held[a_] & ~held[c_]
        np.add.at(b, c_[hit], g[hit] * b[a_[hit]])
    return spla.spsolve(laplacian(conns, g, len(held), held), b)


def single_phase(
    network: Network,
    viscosity: float,
    rate: float | None = None,
    inlet_pressure: float | None = None,
    radius: FloatArray | None = None,
) -> SinglePhase:
    """Steady single-phase flow from the inlet pore to the outlets (p = 0).

    Give either the injection ``rate`` (m³/s) or the ``inlet_pressure`` (Pa).
    """
    if (rate is None) == (inlet_pressure is None):
        raise CaseError("single_phase: give exactly one of rate or inlet_pressure")
    g = throat_conductance(network, viscosity, radius)
    dirichlet = network.outlets.copy()
    b = np.zeros(network.n_pores)
    if rate is not None:
        b[network.inlet] = rate
    else:
        dirichlet[network.inlet] = True
        b[network.inlet] = inlet_pressure
    p = _solve_held(network.throat_conns, g, dirichlet, b)
    i, j = network.throat_conns.T
    return SinglePhase(pressure=p, throat_flow=g * (p[i] - p[j]), conductance=g)


def permeability(network: Network, radius: FloatArray | None = None) -> float:
    """Intrinsic permeability k of the lattice, m², from a linear single-phase solve.

    Pressure Δp on the left column of pores, 0 on the right column, no flow
    through the top and bottom; k = Q μ L / (A Δp) with L the distance between
    the two columns' centres and A = (n d)·(2a) the cross-section.
    """
    mu = 1.0
    r = network.throat_radius if radius is None else radius
    g = conductance(r, network.throat_length, mu)  # whole throats: a slab, not a quadrant
    dp = 1.0
    if network.is_lattice:
        n, d, a = network.n, network.spacing, network.grain_radius
        cols = np.arange(network.n_pores) % n
        inflow, outflow = cols == 0, cols == n - 1
        length = (n - 1) * d
        area = n * d * 2.0 * a
    else:
        # Any pack: the pores on the left wall held at Δp, those on the right at 0;
        # L the distance between the two rows of pore centres, A = height × T.
        inflow = wall_pores(network.pack, network.cells, LEFT)
        outflow = wall_pores(network.pack, network.cells, RIGHT)
        xs = network.pore_coords[:, 0]
        length = float(xs[outflow].mean() - xs[inflow].mean())
        box = network.pack.box
        area = (box[3] - box[1]) * network.pack.thickness_m
    dirichlet = inflow | outflow
    b = np.where(inflow, dp, 0.0)
    p = _solve_held(network.throat_conns, g, dirichlet, b)
    i, j = network.throat_conns.T
    if network.is_lattice:
        left = inflow[i]
        q = float(np.sum(g[left] * (p[i[left]] - p[j[left]])))
    else:
        # the flow out of the held pores, whichever end of a throat they are
        out_i, out_j = inflow[i] & ~inflow[j], inflow[j] & ~inflow[i]
        q = float(np.sum(g[out_i] * (p[i[out_i]] - p[j[out_i]])))
        q += float(np.sum(g[out_j] * (p[j[out_j]] - p[i[out_j]])))
    return q * mu * length / (area * dp)
