"""Closed-loop integer prediction of the quantised factors (entropy codecs 2 and 3, spec §6.4).

- Spatial (bases and mean shape): a per-vertex field over the mesh is smooth, so each vertex is
  predicted from its neighbours that the decoder already has, as in COBRA (Váša & Skala 2009).
  Vertices are visited in breadth-first levels over the face connectivity (level 0: the lowest
  index of each connected component); a level-ℓ vertex is predicted by the rounded mean of its
  level-(ℓ−1) neighbours, optionally extrapolated by the parents' own trend (w/4 of π1 − π2).
  Every level decodes at once, so decoding is a loop over levels only.
  Without faces, vertices are visited in Morton order of the decoded mean shape (the mean itself
  in index order) and predicted by the previous vertex.
- Temporal (coefficients): the previous frame's integer (first difference along time).

Prediction works on integers, so the decoder reproduces the encoder's predictions exactly: no
drift. For integer sums S over n parents the prediction is ⌊(2S + n) / (2n)⌋.

based on: Váša & Skala, "COBRA: Compression of the basis for PCA represented animations",
Computer Graphics Forum 28(6), 2009.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp


@dataclasses.dataclass(frozen=True, eq=False)
class Levels:
    """Breadth-first levels of a vertex graph, each level with its parent matrix.

    Attributes:
        order: int64 [V], vertices sorted by level (ties by index).
        bounds: int64 [n_levels + 1], level ℓ is order[bounds[ℓ]:bounds[ℓ+1]].
        parents: per level ℓ ≥ 1, a sparse int64 [n_ℓ, V] 0/1 matrix of its parents.
        counts: per level ℓ ≥ 1, int64 [n_ℓ] parent counts (≥ 1).
    """

    order: np.ndarray
    bounds: np.ndarray
    parents: tuple
    counts: tuple


def mesh_levels(faces: np.ndarray, n_vertices: int) -> Levels:
    """Levels over the edges of `faces` int [T, 3] (isolated vertices are their own seeds)."""
    import scipy.sparse as sp  # on first use: `import apca` and codec-1 decoding skip SciPy
    from scipy.sparse import csgraph

    f = np.asarray(faces, dtype=np.int64)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    adj = sp.csr_matrix((np.ones(i.size, np.int64), (i, j)), shape=(n_vertices, n_vertices))
    adj.data[:] = 1
    _, comp = csgraph.connected_components(adj, directed=False)
    # The lowest vertex index of each component is its seed; one BFS from a virtual source
    # joined to every seed gives all components their levels at once.
    seeds = np.unique(comp, return_index=True)[1]
    src = np.full(seeds.size, n_vertices)
    ext = sp.csr_matrix(
        (np.ones(i.size + 2 * seeds.size, np.int64), (np.r_[i, src, seeds], np.r_[j, seeds, src])),
        shape=(n_vertices + 1, n_vertices + 1),
    )
    nodes, pred = csgraph.breadth_first_order(ext, n_vertices, directed=False)
    d = np.zeros(n_vertices + 1, np.int64)
    for chunk in _parents_first(nodes, pred):
        d[chunk] = d[pred[chunk]] + 1
    level = d[:n_vertices] - 1
    return _levels_from(level, adj)


def _parents_first(nodes: np.ndarray, pred: np.ndarray):
    """Yield the BFS nodes (seed excluded) in runs whose parents were all yielded before."""
    done = np.zeros(pred.size, bool)
    done[nodes[0]] = True
    rest = nodes[1:]
    while rest.size:
        ready = done[pred[rest]]
        # BFS order keeps parents ahead of children, so a prefix of `rest` is always ready.
        stop = int(np.argmin(ready)) if not ready.all() else rest.size
        yield rest[:stop]
        done[rest[:stop]] = True
        rest = rest[stop:]


def _levels_from(level: np.ndarray, adj: sp.csr_matrix) -> Levels:
    import scipy.sparse as sp

    order = np.lexsort((np.arange(level.size), level))
    n_levels = int(level.max()) + 1 if level.size else 0
    bounds = np.searchsorted(level[order], np.arange(n_levels + 1))
    parents, counts = [], []
    for ell in range(1, n_levels):
        rows = order[bounds[ell] : bounds[ell + 1]]
        sub = adj[rows].tocoo()
        keep = level[sub.col] == ell - 1
        m = sp.csr_matrix(
            (np.ones(keep.sum(), np.int64), (sub.row[keep], sub.col[keep])),
            shape=(rows.size, level.size),
        )
        parents.append(m)
        counts.append(np.asarray(m.sum(axis=1)).ravel().astype(np.int64))
    return Levels(order, bounds, tuple(parents), tuple(counts))


def _predict(m: sp.csr_matrix, n: np.ndarray, q: np.ndarray) -> np.ndarray:
    s = m @ q
    return (2 * s + n[:, None]) // (2 * n[:, None])


def _extrapolate(p1: np.ndarray, p2: np.ndarray, w: int) -> np.ndarray:
    """p1 + ⌊(w·(p1 − p2) + 2) / 4⌋: linear extrapolation by w/4 of the parents' trend."""
    return p1 + (w * (p1 - p2) + 2) // 4


def spatial_residual(q: np.ndarray, levels: Levels, w: int = 0) -> np.ndarray:
    """Residuals int64 [V, k] of integer fields q [V, k], rows in level order.

    π1(v) is the rounded mean of v's parents' codes (a seed's own code), π2(v) the rounded mean
    of its parents' π1; the prediction is π1 + ⌊(w·(π1 − π2) + 2)/4⌋ for w in 0..4 quarters.
    """
    return spatial_residuals(q, levels, (w,))[0]


def spatial_residuals(q: np.ndarray, levels: Levels, weights) -> list[np.ndarray]:
    """`spatial_residual(q, levels, w)` for each w of `weights`; π1 and π2 are computed once."""
    q = np.asarray(q, dtype=np.int64)
    pi1 = q.copy()
    b = levels.bounds
    for ell, (m, n) in enumerate(zip(levels.parents, levels.counts), start=1):
        rows = levels.order[b[ell] : b[ell + 1]]
        pi1[rows] = _predict(m, n, q)
    p1 = pi1[levels.order]
    p2 = p1.copy()  # π2 in level order (only the rows past the seeds are used)
    for ell, (m, n) in enumerate(zip(levels.parents, levels.counts), start=1):
        p2[b[ell] : b[ell + 1]] = _predict(m, n, pi1)
    out = []
    for w in weights:
        r = q[levels.order].copy()
        if b.size > 1:
            tail = slice(int(b[1]), None)
            r[tail] -= _extrapolate(p1[tail], p2[tail], w) if w else p1[tail]
        out.append(r)
    return out


def spatial_reconstruct(r: np.ndarray, levels: Levels, w: int = 0) -> np.ndarray:
    """Inverse of `spatial_residual`: integer fields int64 [V, k] in vertex order."""
    q = np.zeros(r.shape, np.int64)
    b = levels.bounds
    if b.size > 1:
        q[levels.order[: b[1]]] = r[: b[1]]
    pi1 = q.copy()
    for ell, (m, n) in enumerate(zip(levels.parents, levels.counts), start=1):
        rows = levels.order[b[ell] : b[ell + 1]]
        pi1[rows] = _predict(m, n, q)
        pred = _extrapolate(pi1[rows], _predict(m, n, pi1), w) if w else pi1[rows]
        q[rows] = r[b[ell] : b[ell + 1]] + pred
    return q


def morton_order(points: np.ndarray) -> np.ndarray:
    """Vertex order along the Morton (Z-order) curve of `points` [V, 3] on a 2^10 grid."""
    p = np.asarray(points, dtype=np.float64)
    lo, hi = p.min(0), p.max(0)
    g = np.clip(((p - lo) / np.where(hi > lo, hi - lo, 1.0) * 1023.0).astype(np.int64), 0, 1023)
    code = np.zeros(p.shape[0], np.int64)
    for bit in range(10):
        for a in range(3):
            code |= ((g[:, a] >> bit) & 1) << (3 * bit + a)
    return np.lexsort((np.arange(p.shape[0]), code))


def delta_residual(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """First differences along `axis` (the first entry kept): temporal or chain prediction."""
    return np.diff(np.asarray(q, dtype=np.int64), axis=axis, prepend=0)


def delta_reconstruct(r: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.cumsum(np.asarray(r, dtype=np.int64), axis=axis)
