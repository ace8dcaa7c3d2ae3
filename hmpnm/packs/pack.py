"""The grain pack: centres, radii, supports, cell thickness (MODEL.md §12)."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

#: Wall tags of a grain (bit flags): which box side it rests on.
LEFT, RIGHT, BOTTOM, TOP = 1, 2, 4, 8


@dataclass(frozen=True, kw_only=True, eq=False)
class Pack:
    """A quasi-2-D grain pack in a box, SI units.

    The network is derived from it (pores are the cells of the triangulation of
    the centres), never the other way round.
    """

    kind: str
    """The generator: one of :data:`hmpnm.case.schema.PACK_KINDS`."""
    domain: str
    """"quarter" (inlet at the top-right corner, outlets on the left and bottom walls)
    or "full" (inlet at the centre, outlets on every wall)."""
    positions: FloatArray
    """(N, 2) grain centres in the confined initial state, m."""
    radii: FloatArray
    """(N,) grain radii, m."""
    walls: IntArray
    """(N,) wall tags (:data:`LEFT` | :data:`RIGHT` | :data:`BOTTOM` | :data:`TOP`)
    of the grains that rest on a side of the box, 0 elsewhere."""
    thickness_m: float
    """The cell thickness T, m (2a on the lattice, 2·max a_i in general)."""
    box: tuple[float, float, float, float]
    """(x_min, y_min, x_max, y_max), m: the box the grains fill."""
    lattice_n: int | None = None
    """n of the square lattice ((n + 1)² grains), None for any other pack."""
    held_extra: BoolArray | None = None
    """(N,) grains held in x and y besides the walls' supports (a random pack's
    rattlers), or None."""
    info: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    """What the generator reports: packing fraction, coordination number, …"""

    @property
    def n_grains(self) -> int:
        return self.positions.shape[0]

    @property
    def mean_radius(self) -> float:
        """ā, m (exactly the radius where every grain has the same)."""
        r = self.radii
        return float(r[0]) if np.all(r == r[0]) else float(r.mean())

    @property
    def held(self) -> BoolArray:
        """(N, 2) True where a grain's x / y is held (:func:`supports`, and
        :attr:`held_extra`)."""
        fixed = supports(self.walls, self.domain)
        if self.held_extra is not None:
            fixed[self.held_extra, :] = True
        return fixed


def supports(walls: IntArray, domain: str) -> BoolArray:
    """The supports of grains resting on the walls (MODEL.md §4, §12), (N, 2) bool.

    Quarter domain: grains on the left and bottom walls (the outlets' side) are held;
    grains on the top wall roll on it (y held), on the right wall (x held).  Full
    domain: every grain on a wall is held.
    """
    w = np.asarray(walls, dtype=np.int64)
    on = lambda tag: (w & tag) != 0  # noqa: E731
    fixed = np.zeros((w.size, 2), dtype=bool)
    if domain == "quarter":
        hold = on(LEFT) | on(BOTTOM)
        fixed[hold, :] = True
        fixed[on(TOP), 1] = True
        fixed[on(RIGHT), 0] = True
    else:
        fixed[w != 0, :] = True
    return fixed


def frozen_info(**values: Any) -> MappingProxyType:
    """A read-only mapping for :attr:`Pack.info`."""
    return MappingProxyType(dict(values))


def wall_pores(pack: Pack, cells, wall: int) -> BoolArray:
    """(Np,) True for the pores on ``wall``: a cell edge whose two grains rest on it, or
    a boundary edge whose two grains stand within a_max of it (surface to wall: a
    grain a peeled sliver left set back from the wall).  On the square lattice, its
    first column or row of cells."""
    from .cells import boundary_corners

    x, r = pack.positions, pack.radii
    x0, y0, x1, y1 = pack.box
    gap = {LEFT: x[:, 0] - x0, RIGHT: x1 - x[:, 0], BOTTOM: x[:, 1] - y0, TOP: y1 - x[:, 1]}[
        wall
    ] - r
    near = gap < r.max()
    tagged = (pack.walls & wall) != 0
    g, gn = cells.grains, cells.grains[cells.next_corner]
    on = tagged[g] & tagged[gn]
    if pack.kind != "square":
        # (not on the lattice, whose boundary rows are its walls: compressed to
        # spacings under a (S36), a side's edges near a corner have both grains
        # within a_max of the other wall)
        on |= boundary_corners(cells) & near[g] & near[gn]
    out = np.zeros(cells.n_pores, dtype=bool)
    out[cells.corner_pore[on]] = True
    return out
