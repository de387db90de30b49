"""Closed-loop integer prediction of the quantised factors (entropy codecs 2 and 3, spec §6.4).

- Spatial (bases and mean shape): a per-vertex field over the mesh is smooth, so each vertex is
  predicted from its neighbours that the decoder already has, as in COBRA (Váša & Skala 2009).
  Vertices are visited in breadth-first levels over the face connectivity (level 0: the lowest
  index of each connected component); a level-ℓ vertex is predicted by the rounded mean of its
  level-(ℓ−1) neighbours, optionally extrapolated by the parents' own trend (w/4 of π1 − π2).
  The decoder's level walk is compiled (`_prediction_kernel`); the encoder predicts each
  level at once with sparse products.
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
import functools
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import scipy.sparse as sp


@dataclasses.dataclass(frozen=True, eq=False)
class Levels:
    """Breadth-first levels of a vertex graph with each vertex's parents.

    Attributes:
        order: int64 [V], vertices sorted by level (ties by index).
        bounds: int64 [n_levels + 1], level ℓ is order[bounds[ℓ]:bounds[ℓ+1]].
        ptr, index: int64 [V + 1] and [ptr[V]], the parents (neighbours one level up, sorted)
            of vertex order[i] are index[ptr[i]:ptr[i + 1]]; none at level 0.
    """

    order: np.ndarray
    bounds: np.ndarray
    ptr: np.ndarray
    index: np.ndarray

    @functools.cached_property
    def parents(self) -> tuple:
        """Per level ℓ ≥ 1, a sparse int64 [n_ℓ, V] 0/1 matrix of its parents (the encoder's
        vectorised predictor)."""
        import scipy.sparse as sp

        b, p, v = self.bounds, self.ptr, self.order.size
        return tuple(
            sp.csr_matrix(
                (
                    np.ones(p[b[ell + 1]] - p[b[ell]], np.int64),
                    self.index[p[b[ell]] : p[b[ell + 1]]],
                    p[b[ell] : b[ell + 1] + 1] - p[b[ell]],
                ),
                shape=(b[ell + 1] - b[ell], v),
            )
            for ell in range(1, b.size - 1)
        )

    @functools.cached_property
    def counts(self) -> tuple:
        """Per level ℓ ≥ 1, int64 [n_ℓ] parent counts (≥ 1)."""
        n = np.diff(self.ptr)
        b = self.bounds
        return tuple(n[b[ell] : b[ell + 1]] for ell in range(1, b.size - 1))


def mesh_levels(faces: np.ndarray, n_vertices: int) -> Levels:
    """Levels over the edges of `faces` int [T, 3] (isolated vertices are their own seeds):
    each connected component's BFS levels from its lowest vertex index."""
    from ._prediction_kernel import levels, neighbours

    f = np.asarray(faces)
    # the decoder's int32 faces as they are (no int64 copy); anything else as int64
    f = np.ascontiguousarray(f if f.dtype == np.int32 else f.astype(np.int64)).reshape(-1, 3)
    return Levels(*levels(*neighbours(f, int(n_vertices)), int(n_vertices)))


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
    r = np.asarray(r, dtype=np.int64)
    flat = r.reshape(r.shape[0], -1)
    return spatial_reconstruct_rows(flat.T, levels, np.full(flat.shape[1], w)).T.reshape(r.shape)


def spatial_reconstruct_rows(rows: np.ndarray, levels: Levels, weights) -> np.ndarray:
    """`spatial_reconstruct` of each residual row of rows int64 [k, V] (level order) with its
    own weight weights[i], in one compiled pass: fields [k, V] in vertex order."""
    from ._prediction_kernel import reconstruct_rows

    return reconstruct_rows(
        np.ascontiguousarray(rows, dtype=np.int64),
        levels.order,
        levels.bounds,
        levels.ptr,
        levels.index,
        np.asarray(weights, np.int64).reshape(-1),
    )


def spatial_reconstruct_levels(
    q: np.ndarray, levels: Levels, weights, *, scratch: np.ndarray
) -> np.ndarray:
    """`spatial_reconstruct_rows` of residuals held transposed, q int64 [V, k] by level position
    (C order; overwritten with the fields): fields [k, V] in vertex order. scratch: int64 with
    room for V · k values, used where some weight is > 0. The decoder reuses q and scratch for
    every axis: fresh pages cost more than the reconstruction on some machines."""
    from ._prediction_kernel import reconstruct_levels

    v, k = q.shape
    w = np.asarray(weights, np.int64).reshape(-1)
    out = np.empty((k, v), np.int64)
    pi1 = scratch[: v * k].reshape(v, k) if w.any() else np.empty((0, k), np.int64)
    reconstruct_levels(q, levels.order, levels.bounds, levels.ptr, levels.index, w, pi1, out)
    return out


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
