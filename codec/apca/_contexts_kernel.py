"""Per-level contexts of entropy codec 3's basis rows, compiled (numba).

The decoder walks each basis row level by level (a level's parents must be decoded first), so
rows × levels small steps: one compiled call per level instead of a dozen NumPy calls gives the
same classes, signs and stable class order. `_contexts.read_row` imports this module on first
use, so `import apca` does not pay numba's import.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def level_contexts(rv, activity, verts, ptr, parents, edges):
    """(class, sign, order, counts) of a level's vertices `verts`, vertex i's parents
    parents[ptr[i]:ptr[i + 1]]: class = the number of `edges` ≤ activity[v] + 2·max
    |rv[parents]|, sign = −1 where the parents' residuals sum below 0 else +1, order = the
    vertices stably sorted by class, counts per class."""
    n = verts.size
    n_classes = edges.size + 1
    cls = np.empty(n, np.int64)
    sign = np.empty(n, np.int64)
    counts = np.zeros(n_classes, np.int64)
    for i in range(n):
        top, total = 0, 0
        for j in range(ptr[i], ptr[i + 1]):
            x = rv[parents[j]]
            total += x
            if abs(x) > top:
                top = abs(x)
        t = activity[verts[i]] + 2 * top
        c = 0
        while c < edges.size and edges[c] <= t:
            c += 1
        cls[i] = c
        sign[i] = -1 if total < 0 else 1
        counts[c] += 1
    start = np.zeros(n_classes, np.int64)
    for c in range(1, n_classes):
        start[c] = start[c - 1] + counts[c - 1]
    order = np.empty(n, np.int64)
    for i in range(n):
        order[start[cls[i]]] = i
        start[cls[i]] += 1
    return cls, sign, order, counts


@numba.njit(cache=True, nogil=True)
def place(rv, verts, order, sign, vals):
    """rv[verts[order[j]]] = sign[order[j]] · vals[j]: the class-ordered symbols back in place."""
    for j in range(order.size):
        i = order[j]
        rv[verts[i]] = sign[i] * vals[j]
