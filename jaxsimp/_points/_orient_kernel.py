"""Normal orientation by minimum-spanning-tree propagation, compiled (numba).

scipy's csgraph route (symmetrised COO → CSR, `minimum_spanning_tree`, connected components,
a rooted BFS, pointer jumping) took 5.7 s and 665 MB above its input on 2 million points;
Prim's algorithm over the kNN graph, run from the highest point of each component, builds the
same tree (where no two weights tie) and hands each point its sign as it joins, in one CSR
of the graph and an indexed heap of the frontier. `orient_normals` imports this module on first use.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _symmetric_csr(nb):
    """Start offsets [N + 1] and targets of the graph with every kNN edge in both directions."""
    n, k = nb.shape
    start = np.zeros(n + 1, np.int64)
    for i in range(n):
        for c in range(k):
            j = nb[i, c]
            if j != i:
                start[i + 1] += 1
                start[j + 1] += 1
    for i in range(n):
        start[i + 1] += start[i]
    fill = start[:-1].copy()
    adj = np.empty(start[n], np.int32)
    for i in range(n):
        for c in range(k):
            j = nb[i, c]
            if j != i:
                adj[fill[i]] = j
                fill[i] += 1
                adj[fill[j]] = i
                fill[j] += 1
    return start, adj


@numba.njit(cache=True, nogil=True)
def _sift_up(heap, pos, key, at):
    item = heap[at]
    while at > 0:
        up = (at - 1) >> 1
        if key[heap[up]] <= key[item]:
            break
        heap[at] = heap[up]
        pos[heap[at]] = at
        at = up
    heap[at] = item
    pos[item] = at


@numba.njit(cache=True, nogil=True)
def _pop(heap, pos, key, size):
    """Remove and return the point of least key from a heap of `size` points."""
    top = heap[0]
    pos[top] = -1
    size -= 1
    if size > 0:
        item = heap[size]
        at = 0
        while True:
            child = 2 * at + 1
            if child >= size:
                break
            if child + 1 < size and key[heap[child + 1]] < key[heap[child]]:
                child += 1
            if key[heap[child]] >= key[item]:
                break
            heap[at] = heap[child]
            pos[heap[at]] = at
            at = child
        heap[at] = item
        pos[item] = at
    return top, size


@numba.njit(cache=True, nogil=True)
def mst_signs(nrm, height, nb):
    """±1 per point: Prim's tree over edge weights 1 − |n_i · n_j|, each component rooted at
    its highest point (largest `height`), whose normal is made to point up (+z); a point's
    sign is its tree parent's, flipped where their normals disagree."""
    n = nrm.shape[0]
    start, adj = _symmetric_csr(nb)
    sign = np.zeros(n, np.int8)
    # An indexed heap with decrease-key: each point is in it at most once, under the weight of
    # its cheapest edge to the tree so far (from `parent`).
    key = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    heap = np.empty(n, np.int64)
    pos = np.full(n, -1, np.int64)
    # In descending height, an unreached point is the highest of a component not yet reached.
    for root in np.argsort(-height, kind="mergesort"):
        if sign[root] != 0:
            continue
        sign[root] = 1 if nrm[root, 2] >= 0 else -1
        heap[0], pos[root], size = root, 0, 1
        while size > 0:
            v, size = _pop(heap, pos, key, size)
            u = parent[v]
            if u >= 0:
                dot = nrm[u, 0] * nrm[v, 0] + nrm[u, 1] * nrm[v, 1] + nrm[u, 2] * nrm[v, 2]
                sign[v] = sign[u] if dot >= 0 else -sign[u]
            for e in range(start[v], start[v + 1]):
                j = adj[e]
                if sign[j] != 0:
                    continue
                w = 1.0 - abs(nrm[v, 0] * nrm[j, 0] + nrm[v, 1] * nrm[j, 1] + nrm[v, 2] * nrm[j, 2])
                if w < key[j]:
                    key[j], parent[j] = w, v
                    if pos[j] < 0:
                        heap[size], pos[j] = j, size
                        size += 1
                    _sift_up(heap, pos, key, pos[j])
    return sign
