"""Compiled (numba) loops of the flow engine: cluster search (invasion percolation is in _ip).

Each kernel has a plain-Python twin in the tests (the slow, obvious oracle).
Kernels take only numpy arrays and scalars.
"""

from __future__ import annotations

import numpy as np

from ._jit import kernel


@kernel
def search_cluster(start, blocked, outlets, indptr, neighbours, mark, stamp):  # pragma: no cover
    """Breadth-first search over unblocked pores from ``start``.

    Stops as soon as an outlet is reached.  Returns (reached_outlet, visited)
    where visited lists the pores seen (all of the cluster when no outlet was
    reached).  ``mark`` is a scratch int array; ``stamp`` a value not yet in it.
    """
    queue = np.empty(indptr.size - 1, dtype=np.int64)
    head = 0
    tail = 0
    queue[tail] = start
    tail += 1
    mark[start] = stamp
    if outlets[start]:
        return True, queue[:tail]
    while head < tail:
        p = queue[head]
        head += 1
        for k in range(indptr[p], indptr[p + 1]):
            q = neighbours[k]
            if blocked[q] or mark[q] == stamp:
                continue
            mark[q] = stamp
            queue[tail] = q
            tail += 1
            if outlets[q]:
                return True, queue[:tail]
    return False, queue[:tail]
