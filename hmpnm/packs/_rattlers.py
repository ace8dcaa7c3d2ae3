"""Rattlers of ``random_pack`` (dimensionless, as :mod:`hmpnm.packs._relax`): the
grains outside the contact graph's 3-core, and moving them clear of what they touch
with the backbone held."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._enthalpy import candidate_pairs, pair_overlaps, wall_overlaps
from ._lbfgs import lbfgs

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]

# rattlers are left this far (in a_ref) off what they touched: zero force, and a margin
# of ~10³ round-offs when the positions are scaled to metres and overlaps recomputed
RATTLER_GAP = 1e-10
RATTLER_MOVE = 0.4  # the farthest (in a_ref) a rattler is moved to find it room


def contact_counts(
    x: FloatArray, radii: FloatArray, box: FloatArray, pairs: IntArray
) -> tuple[IntArray, FloatArray, FloatArray]:
    """Pairs with δ > 0, their overlaps, and every grain's wall overlaps (N, 4)."""
    delta = pair_overlaps(x, radii, pairs)
    on = delta > 0
    return pairs[on], delta[on], wall_overlaps(x, radii, box)


def find_rattlers(n: int, contacts: IntArray, wall_delta: FloatArray) -> BoolArray:
    """Rattlers: grains outside the 3-core of the contact graph (walls count as contacts).

    A frictionless disk needs at least d + 1 = 3 contacts to be in stable equilibrium;
    grains with fewer are pruned, their contacts removed from their neighbours' counts,
    until every grain left has 3 or more."""
    rattler = np.zeros(n, dtype=bool)
    walls = np.count_nonzero(wall_delta > 0, axis=1)
    while True:
        live = ~(rattler[contacts[:, 0]] | rattler[contacts[:, 1]])
        c = contacts[live]
        count = walls + np.bincount(c[:, 0], minlength=n) + np.bincount(c[:, 1], minlength=n)
        new = (count < 3) & ~rattler
        if not new.any():
            return rattler
        rattler |= new


def clear_rattlers(
    x: FloatArray,
    radii: FloatArray,
    box: FloatArray,
    rattler: BoolArray,
    gap: float,
    max_move: float,
    max_sweeps: int = 200,
) -> tuple[FloatArray, bool]:
    """Move rattlers out of every overlap, backbone fixed.

    Each sweep moves every overlapping rattler by the sum of its overlaps plus ``gap``
    along their normals (half each for a rattler–rattler pair), and off the walls to
    ``gap``; it stops when no rattler overlaps anything.  A rattler the sweeps leave
    overlapping moves to the nearest free point within ``max_move``; if one has none,
    all are placed at once by :func:`_spread`.  The pairs are
    found afresh with a skin of 2 × ``max_move``, more than any rattler moves here.
    Returns (positions, success)."""
    x0, x = x, x.copy()
    idx = np.flatnonzero(rattler)
    if idx.size == 0:
        return x, True
    pairs = candidate_pairs(x, radii, 2.0 * max_move)
    mine = pairs[rattler[pairs[:, 0]] | rattler[pairs[:, 1]]]
    lo, hi = radii[idx, None] + gap, box[None, :] - radii[idx, None] - gap
    for _ in range(max_sweeps):
        d = x[mine[:, 1]] - x[mine[:, 0]]
        r = np.sqrt(np.sum(d**2, axis=1))
        delta = radii[mine[:, 0]] + radii[mine[:, 1]] - r
        bad = delta > 0
        walls_bad = (x[idx] < lo - gap) | (x[idx] > hi + gap)
        if not bad.any() and not walls_bad.any():
            return x, True
        p, nv, dl = mine[bad], d[bad] / r[bad, None], delta[bad] + gap
        both = rattler[p[:, 0]] & rattler[p[:, 1]]
        share = np.where(both, 0.5, 1.0) * dl
        move = np.zeros_like(x)
        for k in range(2):
            move[:, k] += np.bincount(p[:, 1], share * nv[:, k], x.shape[0])
            move[:, k] -= np.bincount(p[:, 0], share * nv[:, k], x.shape[0])
        move[~rattler] = 0.0
        x += move
        x[idx] = np.clip(x[idx], lo, hi)
    # what the sweeps leave is a rattler pressed between two near-opposite neighbours
    # (an unstable strut: the pushes cancel); look for room beside it instead
    for i in idx:
        if not _escape(x, radii, box, int(i), mine, gap, max_move):
            # jammed with another rattler that must move too: both at once
            return _spread(x, x0, radii, box, rattler, mine, gap, max_move)
    return x, True


def _spread(
    x: FloatArray,
    x0: FloatArray,
    radii: FloatArray,
    box: FloatArray,
    rattler: BoolArray,
    pairs: IntArray,
    gap: float,
    max_move: float,
    max_iter: int = 2000,
) -> tuple[FloatArray, bool]:
    """Minimise ½ Σ (overlap + 2 gap)₊² over ``pairs`` and the walls by L-BFGS over
    the rattlers' centres, the others held: zero, and then every rattler ``gap`` or
    more off what it touches, once they are all placed clear.  Fails if that needs a
    rattler moved more than ``max_move`` from ``x0``.  Returns (positions, success).

    The sweeps and the one-grain escapes cannot free two rattlers that block each
    other (a strut of one grain pressed against another rattler held in a cage by
    its other contacts: 441 grains, seed 0, E*/σ' = 2·10⁴)."""
    idx = np.flatnonzero(rattler)
    i, j = pairs[:, 0], pairs[:, 1]
    reach = radii[i] + radii[j] + 2.0 * gap
    lo, hi = radii[idx, None] + 2.0 * gap, box[None, :] - radii[idx, None] - 2.0 * gap
    n = x.shape[0]

    def fun(z: FloatArray) -> tuple[float, FloatArray]:
        xx = x.copy()
        xx[idx] = z.reshape(-1, 2)
        d = xx[j] - xx[i]
        r = np.hypot(d[:, 0], d[:, 1])
        o = np.maximum(reach - r, 0.0)
        pull = (o / np.where(r > 0.0, r, 1.0))[:, None] * d  # ∂(½ o²)/∂x_i; minus for j
        g = np.zeros((n, 2))
        for k in range(2):
            g[:, k] = np.bincount(i, pull[:, k], n) - np.bincount(j, pull[:, k], n)
        wl, wh = np.maximum(lo - xx[idx], 0.0), np.maximum(xx[idx] - hi, 0.0)
        f = 0.5 * float(o @ o + np.sum(wl**2) + np.sum(wh**2))
        return f, (g[idx] - wl + wh).ravel()

    res = lbfgs(fun, x[idx].ravel(), lambda z, g: not g.any(), max_iter=max_iter)
    out = x.copy()
    out[idx] = res.z.reshape(-1, 2)
    moved = float(np.max(np.hypot(*(out[idx] - x0[idx]).T)))
    return out, bool(res.converged and moved <= max_move)


def _escape(
    x: FloatArray,
    radii: FloatArray,
    box: FloatArray,
    i: int,
    pairs: IntArray,
    gap: float,
    max_move: float,
    rings: int = 40,
    angles: int = 64,
) -> bool:
    """Move grain i (in place) to the nearest point, on rings of radius up to
    ``max_move`` around it, where it overlaps nothing (to ``gap``); others held."""
    mine = pairs[(pairs[:, 0] == i) | (pairs[:, 1] == i)]
    other = np.where(mine[:, 0] == i, mine[:, 1], mine[:, 0])
    reach = radii[other] + radii[i] + gap
    rr = np.concatenate([[0.0], np.arange(1, rings + 1) * (max_move / rings)])
    phi = np.arange(angles) * (2.0 * np.pi / angles)
    lo, hi = radii[i] + gap, box - radii[i] - gap
    for r in rr:
        cand = x[i] + r * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        d = cand[:, None, :] - x[other][None, :, :]
        free = np.all(np.sum(d**2, axis=2) >= reach[None, :] ** 2, axis=1)
        free &= np.all((cand >= lo) & (cand <= hi), axis=1)
        if free.any():
            x[i] = cand[np.argmax(free)]
            return True
    return False
