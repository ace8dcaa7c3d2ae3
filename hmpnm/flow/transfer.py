"""A drainage state carried from one network of a pack to its rebuilt network
(issue 22, "Follow the fracture").

The invading fluid of every old pore is spread over its polygon and handed to the
new pores it overlaps, in proportion to the common areas (both sets of cells at
the grains' current positions, :func:`~hmpnm.packs.overlap.overlap_areas`), so
the transferred volumes sum to the old ones.  That field is then made a state of
the piston-like engine (MODEL.md §3), which fills only front pores partly:

- the invaded cluster grows from the new inlet through the pores at least
  ``invaded_fraction`` of whose area was invaded (most first, no outlet, while
  the invading volume lasts); each is full;
- the trapped set is recomputed on the new network (defending clusters with no
  outlet); a trapped pore keeps its transferred fluid;
- the front (the free pores next to the cluster) keeps what it was handed, below
  each pore's volume, and the volume difference — the invading volume less all
  the above, exactly rounded — goes into the front: in proportion to its room
  if positive, to its fluid if negative (a front without the room makes its
  fullest pore join the cluster; a cluster holding more than there is gives back
  its last pores), the last ulp into the front pore with the most room.  Σ
  invading volume is the old one to round-off, and an unchanged network gets its
  state back bit for bit (the difference is then exactly 0).

Pressures: each new pore takes the area-weighted mean of the old pores' (a
trapped pore freezes it); a meniscus is guessed open where its grain pair's was
(the active-set solve corrects the guess).  Time, events and the storage owed
carry over.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numpy.typing import NDArray

from ..errors import CaseError
from ..network import Network
from ..packs.overlap import overlap_areas
from .stepper import DrainageState

FloatArray = NDArray[np.float64]

#: A front pore holds at most this fraction of its volume (1 would be full).
FRONT_CAP = 1.0 - 1e-9


def transferred_volumes(
    old: Network, new: Network, values: FloatArray, overlaps: tuple | None = None
) -> FloatArray:
    """Per-pore amounts ``values`` (old pores) handed to ``new``'s pores by overlap area
    (each old pore's amount spread over its polygon; old pores overlapping no new
    pore hand nothing), at ``new``'s grain positions.  ``overlaps``: the
    :func:`~hmpnm.packs.overlap.overlap_areas` of the two, if at hand."""
    ii, jj, aa = overlaps or overlap_areas(new.particle_coords, old.cells, new.cells)
    tot = np.bincount(ii, weights=aa, minlength=old.n_pores)
    w = aa / tot[ii]
    return np.bincount(jj, weights=w * np.asarray(values, dtype=float)[ii], minlength=new.n_pores)


def _area_mean(new: Network, values: FloatArray, overlaps: tuple) -> FloatArray:
    """Area-weighted mean over each new pore of the old pores' ``values``."""
    ii, jj, aa = overlaps
    tot = np.bincount(jj, weights=aa, minlength=new.n_pores)
    w = aa / tot[jj]  # exactly 1 where a new pore overlaps one old pore
    return np.bincount(jj, weights=w * np.asarray(values, dtype=float)[ii], minlength=new.n_pores)


def _trapped(net: Network, invaded: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Defending pores in clusters (over defending pores) with no outlet."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    c = net.throat_conns
    keep = ~invaded[c[:, 0]] & ~invaded[c[:, 1]]
    n = net.n_pores
    g = sp.coo_matrix((np.ones(int(keep.sum())), (c[keep, 0], c[keep, 1])), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    reach = np.zeros(lab.max() + 1, dtype=bool)
    reach[lab[net.outlets & ~invaded]] = True
    return ~invaded & ~reach[lab]


def transfer_state(
    old: Network,
    state: DrainageState,
    new: Network,
    *,
    invaded_fraction: float = 0.5,
    overlaps: tuple | None = None,
) -> DrainageState:
    """``state`` (on ``old``) as a state on the rebuilt ``new`` (same grains, at
    ``new.particle_coords``); Σ invading volume is conserved to round-off.

    A new pore joins the invaded cluster where at least ``invaded_fraction`` of its
    area was invaded (and it is reached from the new inlet through such pores, and
    the fluid lasts).  ``state.pressure`` must be the current field (the last step
    asked for its pressure).  On an unchanged network the state comes back as it was.
    ``overlaps``: :func:`~hmpnm.packs.overlap.overlap_areas` of the two, if at hand."""
    if not 0.0 < invaded_fraction <= 1.0:
        raise CaseError(f"invaded_fraction = {invaded_fraction!r}: allowed range is (0, 1]")
    vol_old = np.asarray(state.invader_volume, dtype=float)
    ov = overlaps or overlap_areas(new.particle_coords, old.cells, new.cells)
    v = transferred_volumes(old, new, vol_old, ov)
    cap = new.pore_volume
    share = _area_mean(new, np.asarray(state.invaded, dtype=float), ov)
    p = _area_mean(new, state.pressure, ov)
    indptr, nbrs, _ = new.adjacency
    n = new.n_pores
    total = math.fsum(vol_old.tolist())

    # The cluster: grown from the inlet through the pores invaded by area, most first
    # (the fluid's bound with slack for the sum's rounding: the loop below settles it).
    invaded = np.zeros(n, dtype=bool)
    order: list[int] = []
    heap: list[tuple[float, int]] = []
    held = 0.0

    def add(k: int) -> None:
        invaded[k] = True
        order.append(k)
        for q in nbrs[indptr[k] : indptr[k + 1]]:
            if not invaded[q] and not new.outlets[q]:
                heapq.heappush(heap, (-share[q], int(q)))

    add(new.inlet)
    held = cap[new.inlet]
    while heap:
        ms, k = heapq.heappop(heap)
        if invaded[k] or -ms < invaded_fraction or held + cap[k] > total * (1.0 + 1e-9):
            continue
        add(k)
        held += cap[k]
    for _ in range(n + 1):
        trapped = _trapped(new, invaded)
        vol = np.where(invaded, cap, np.where(trapped, np.minimum(v, cap), 0.0))
        near = np.zeros(n, dtype=bool)
        near[nbrs[np.concatenate([np.arange(indptr[k], indptr[k + 1]) for k in order])]] = True
        fk = np.flatnonzero(near & ~invaded & ~trapped)
        room = FRONT_CAP * cap[fk]
        f0 = np.clip(v[fk], 0.0, room)
        # The volume difference, exactly rounded (0 where nothing changed).
        kept = vol[invaded | trapped]
        d = math.fsum([*vol_old.tolist(), *(-kept).tolist(), *(-f0).tolist()])
        if d < 0.0 and math.fsum(f0.tolist()) < -d:
            if len(order) == 1:
                raise CaseError(
                    "flow state: the new inlet pore and the trapped fluid hold more than the "
                    "invading volume"
                )
            invaded[order.pop()] = False  # the last pore added gives its fluid back
            continue
        if d > 0.0 and math.fsum((room - f0).tolist()) < d:
            free = fk[~new.outlets[fk]]
            if free.size == 0:
                raise CaseError("flow state: the invading volume reaches an outlet at the rebuild")
            k = int(free[np.argmax(v[free] / cap[free])])  # the fullest front pore joins
            invaded[k] = True
            order.append(k)
            continue
        break
    else:  # pragma: no cover - every round changes the cluster by one pore
        raise CaseError("flow state: no invaded cluster holds the invading volume")
    if d > 0.0:  # into the front's room, in proportion to it
        free_room = room - f0
        f0 = np.minimum(f0 + d * (free_room / free_room.sum()), room)
    elif d < 0.0:  # out of the front's fluid, in proportion to it
        f0 = f0 * max(1.0 + d / f0.sum(), 0.0)
    vol[fk] = f0
    r = math.fsum([*vol_old.tolist(), *(-vol).tolist()])
    if r != 0.0 and fk.size:  # the last round-off into the front pore with the most room
        j = int(np.argmax(room - f0))
        vol[fk[j]] = min(max(vol[fk[j]] + r, 0.0), room[j])
    front = np.zeros(n, dtype=bool)
    front[fk] = True
    return DrainageState(
        invaded=invaded, trapped=trapped, invader_volume=vol, frozen=np.where(trapped, p, 0.0),
        pressure=p, time=state.time, events=state.events, storage_owed=state.storage_owed,
        **_menisci(old, state, new, invaded, front),
    )  # fmt: skip


def _menisci(old: Network, state: DrainageState, new: Network, invaded, front) -> dict:
    """The candidate menisci of the new state (old candidates' order kept by grain
    pair, new ones after them in throat order) and their first guess (open where
    the pair's meniscus was)."""
    tp = new.throat_conns
    men = (invaded[tp[:, 0]] & front[tp[:, 1]]) | (front[tp[:, 0]] & invaded[tp[:, 1]])
    key = lambda g: (min(g), max(g))  # noqa: E731
    at = {key(g): t for t, g in enumerate(new.throat_particles.tolist())}
    first = [at.get(key(old.throat_particles[t].tolist()), -1) for t in state.candidates]
    first = [t for t in first if t >= 0 and men[t]]
    seen = set(first)
    cand = np.array(first + [t for t in np.flatnonzero(men).tolist() if t not in seen])
    was_open = {key(g) for g in old.throat_particles[np.asarray(state.is_open, bool)].tolist()}
    is_open = np.zeros(new.n_throats, dtype=bool)
    is_open[cand] = [key(g) in was_open for g in new.throat_particles[cand].tolist()]
    return {"candidates": cand.astype(np.int64), "is_open": is_open}
