"""The former invasion-percolation kernels (numba heapq of tuples, argsort +
reverse union–find): the oracle of :func:`hmpnm.flow.invasion_percolation`.

:func:`reference_invasion` returns the same :class:`~hmpnm.flow.InvasionResult`
by the old, obvious path; tests and benchmarks compare against it.
"""

from __future__ import annotations

import heapq

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ..flow.invasion import InvasionResult
from ..network import Network


@njit(cache=True)
def ip_sequence(entry, conns, indptr, throats_of, inlet):  # pragma: no cover - compiled
    """Invasion percolation from one inlet pore, to completion.

    entry: (Nt,) entry pressure per throat; conns: (Nt, 2); indptr/throats_of:
    CSR map pore → incident throats.  Returns (pore_step, entry_at_step,
    order): pore_step[p] is the step at which p was invaded (inlet 0,
    unreachable −1); entry_at_step[k] the entry pressure
    overcome at step k; order[k] the pore invaded at step k.  Ties in entry
    pressure go to the lower throat index.
    """
    n_pores = indptr.size - 1
    pore_step = -np.ones(n_pores, dtype=np.int64)
    entry_at_step = np.zeros(n_pores, dtype=np.float64)
    order = -np.ones(n_pores, dtype=np.int64)
    pore_step[inlet] = 0
    order[0] = inlet
    heap = [(0.0, np.int64(-1))]
    heap.pop()
    for k in range(indptr[inlet], indptr[inlet + 1]):
        t = throats_of[k]
        heapq.heappush(heap, (entry[t], np.int64(t)))
    step = 0
    while len(heap) > 0:
        pc, t = heapq.heappop(heap)
        a = conns[t, 0]
        b = conns[t, 1]
        if pore_step[a] >= 0 and pore_step[b] >= 0:
            continue
        new = b if pore_step[a] >= 0 else a
        step += 1
        pore_step[new] = step
        entry_at_step[step] = pc
        order[step] = new
        for k in range(indptr[new], indptr[new + 1]):
            t2 = throats_of[k]
            other = conns[t2, 0] if conns[t2, 1] == new else conns[t2, 1]
            if pore_step[other] < 0:
                heapq.heappush(heap, (entry[t2], np.int64(t2)))
    return pore_step, entry_at_step[: step + 1], order[: step + 1]


@njit(cache=True)
def _find(parent, x):  # pragma: no cover - compiled
    root = x
    while parent[root] != root:
        root = parent[root]
    while parent[x] != root:
        nxt = parent[x]
        parent[x] = root
        x = nxt
    return root


@njit(cache=True)
def trapped_from_sequence(pore_step, indptr, neighbours, outlets):  # pragma: no cover
    """Pores trapped during an invasion sequence (reverse union-find, Masson 2016).

    A pore is trapped if, just before its step, the defending cluster it
    belongs to holds no outlet pore.  Outlet pores stay escape routes for the
    defending fluid even once invaded (their outer face is the open boundary),
    as in OpenPNM; before breakthrough no outlet is invaded, so this matters
    only after it.  pore_step: (Np,) with −1 for pores never reached (treated
    as invaded last); neighbours: CSR map pore → pores.
    """
    n = pore_step.size
    big = pore_step.max() + 1
    key = np.where(pore_step < 0, big, pore_step)
    key = np.where(outlets, big + 1, key)
    order = np.argsort(-key, kind="mergesort")
    parent = np.arange(n)
    has_outlet = outlets.copy()
    active = np.zeros(n, dtype=np.bool_)
    trapped = np.zeros(n, dtype=np.bool_)
    for idx in range(n):
        p = order[idx]
        active[p] = True
        rp = _find(parent, p)
        for k in range(indptr[p], indptr[p + 1]):
            q = neighbours[k]
            if active[q] and key[q] > key[p]:
                rq = _find(parent, q)
                if rq != rp:
                    parent[rq] = rp
                    has_outlet[rp] = has_outlet[rp] or has_outlet[rq]
        if not has_outlet[rp] and pore_step[p] > 0:
            trapped[p] = True
    return trapped


def reference_invasion(
    network: Network, entry: NDArray[np.float64], trapping: bool = True
) -> InvasionResult:
    """Invasion percolation (with trapping) on throat entry pressures ``entry``, Pa,
    by the former kernels; ties go to the lower throat index."""
    entry = np.ascontiguousarray(entry, dtype=float)
    indptr, nbrs, thr = network.adjacency
    pore_step, entry_at, order = ip_sequence(
        entry, network.throat_conns, indptr, thr, network.inlet
    )
    if trapping:
        trapped = trapped_from_sequence(pore_step, indptr, nbrs, network.outlets)
    else:
        trapped = np.zeros(network.n_pores, dtype=bool)
    keep = ~trapped[order]
    order_kept = order[keep]
    entry_kept = entry_at[keep]
    step = -np.ones(network.n_pores, dtype=np.int64)
    step[order_kept] = np.arange(order_kept.size)
    out_steps = step[network.outlets & (step >= 0)]
    bt = int(out_steps.min()) if out_steps.size else -1
    vol = network.pore_volume
    sat = float(vol[order_kept[: bt + 1]].sum() / vol.sum()) if bt >= 0 else float("nan")
    return InvasionResult(
        pore_step=step,
        trapped=trapped,
        order=order_kept,
        entry_pressure=entry_kept,
        breakthrough_step=bt,
        breakthrough_saturation=sat,
    )
