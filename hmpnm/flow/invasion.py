"""Quasi-static invasion percolation with trapping (MODEL.md §3), in one call."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import CaseError
from ..network import Network
from ..physics.pore import entry_pressure
from . import _ip

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class InvasionResult:
    """Quasi-static drainage from the inlet (invasion percolation)."""

    pore_step: NDArray[np.int64]
    """Step at which each pore was invaded (inlet 0); −1 for never invaded (trapped)."""
    trapped: NDArray[np.bool_]
    """Pores of defending clusters cut off from every outlet."""
    order: NDArray[np.int64]
    """Pores in invasion order (trapped ones left out), inlet first."""
    entry_pressure: FloatArray
    """Entry pressure overcome at each step of ``order``, Pa (0 for the inlet)."""
    breakthrough_step: int
    """Step at which the first outlet pore was invaded."""
    breakthrough_saturation: float
    """Invaded pore volume over total pore volume at breakthrough (outlets included)."""

    def pores_until_breakthrough(self) -> NDArray[np.int64]:
        """Invaded pores in order up to and including the breakthrough step."""
        return self.order[self.pore_step[self.order] <= self.breakthrough_step]


def invasion_percolation(
    network: Network,
    interfacial_tension: float = 0.072,
    contact_angle: float = 0.0,
    radius: FloatArray | None = None,
    entry: FloatArray | None = None,
    trapping: bool = True,
    ties: str = "index",
) -> InvasionResult:
    """Invasion percolation with trapping from the inlet pore (MODEL.md §3).

    Each step invades, through the accessible throat of lowest entry pressure
    2γ cosθ / r (or the given ``entry`` pressures, Pa), the pore behind it.
    Pores whose defending cluster has no path to an outlet are trapped and
    never invaded.  Ties in entry pressure go to the lower throat index
    (``ties="index"``), or, with ``ties="openpnm"``, to the throat earlier in
    ``np.argsort(entry)`` as OpenPNM 3.6 ranks them (its quicksort is not stable,
    so that order can depend on the CPU's sorting kernels).  With distinct entry
    pressures the two agree.
    """
    if ties not in ("index", "openpnm"):
        raise CaseError(f"ties = {ties!r}: must be 'index' or 'openpnm'")
    if entry is None:
        r = network.throat_radius if radius is None else radius
        entry = entry_pressure(r, interfacial_tension, contact_angle)
    entry = np.ascontiguousarray(entry, dtype=float)
    conns = network.throat_conns
    if entry.shape != (conns.shape[0],):
        raise CaseError(f"entry: expected shape ({conns.shape[0]},), got {entry.shape}")
    if np.isnan(entry).any():
        raise CaseError("entry: every entry pressure must be a number (no NaN)")
    if ties == "index":
        perm = _ip.sorted_throats(entry)
    else:
        perm = np.argsort(entry).astype(np.int32)
    got = _ip.invasion(
        perm, entry, conns, network.n_pores, network.inlet, network.outlets, trapping
    )
    step, order_kept = got.pore_step, got.order
    out_steps = step[network.outlets & (step >= 0)]
    bt = int(out_steps.min()) if out_steps.size else -1
    vol = network.pore_volume
    sat = float(vol[order_kept[: bt + 1]].sum() / vol.sum()) if bt >= 0 else float("nan")
    return InvasionResult(
        pore_step=step,
        trapped=got.trapped,
        order=order_kept,
        entry_pressure=got.entry_pressure,
        breakthrough_step=bt,
        breakthrough_saturation=sat,
    )
