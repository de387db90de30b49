"""k nearest neighbours on the device: a tiled brute-force search and a host k-d tree callback.

Tiled search: queries and points are cut into fixed tiles; each step forms one tile × tile
block of squared distances (‖q‖² + ‖p‖² − 2 q·p, about a common centre so that float32 keeps
its digits; elementwise, so that XLA fuses it into the reductions) and merges the block's
`lax.top_k` into a running best-k. Peak memory is a few blocks, whatever N; tile sizes and k
are static, so one compile serves every call of a shape. Work is O(N·M), so it suits small N
or an accelerator; the `"kdtree"` method sends the points to SciPy's cKDTree through
`jax.pure_callback` (O(N log N) on the host) and returns the same neighbours. Both select
neighbours without gradient and recompute the squared distances from the gathered points, so
the distances are differentiable in the positions (the gradient of a minimum is the gradient
at its argmin) and the selection never needs a derivative.

Based on: the brute-force kNN of PyTorch3D's `knn_points` (Ravi et al. 2020, "Accelerating 3D
Deep Learning with PyTorch3D") and Johnson, Douze & Jégou 2019 ("Billion-scale similarity
search with GPUs": tiled distance blocks merged by k-selection); Bentley 1975 (k-d trees).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Bool, Float, Int

from .._types import ArrayLike
from ._safe import float_dtype


def _tiles(a: Array, tile: int, fill) -> Array:
    """`a` [n, ...] padded with `fill` to whole tiles: [n_tiles, tile, ...]."""
    n = a.shape[0]
    pad = -n % tile
    a = jnp.concatenate([a, jnp.full((pad, *a.shape[1:]), fill, a.dtype)]) if pad else a
    return a.reshape(-1, tile, *a.shape[1:])


def _block(q: Array, qn: Array, p: Array, pn: Array) -> Array:
    """Squared distances [tq, tp] by the expansion ‖q‖² + ‖p‖² − 2 q·p, written elementwise:
    XLA fuses it into the reductions that consume it (3.5× faster on the CPU than a K = 3
    matmul, whose block must be materialised)."""
    cross = q[:, None, 0] * p[None, :, 0] + q[:, None, 1] * p[None, :, 1]
    cross = cross + q[:, None, 2] * p[None, :, 2]
    return jnp.maximum(qn[:, None] + pn[None, :] - 2.0 * cross, 0)


def tiled_knn_indices(
    queries: Array, points: Array, valid: Array, *, k: int, tile: int, exclude_self: bool
) -> Array:
    """Indices [Q, k] of the k nearest valid points of every query, nearest first (no gradient).

    exclude_self: queries are the points themselves, and point i is not its own neighbour.
    """
    q = lax.stop_gradient(queries)
    p = lax.stop_gradient(points)
    centre = jnp.sum(jnp.where(valid[:, None], p, 0), 0) / jnp.maximum(jnp.sum(valid), 1)
    q, p = q - centre, p - centre
    tq, tp = min(tile, q.shape[0]), max(min(tile, p.shape[0]), k)
    q_tiles = _tiles(q, tq, 0)
    q_ids = _tiles(jnp.arange(q.shape[0], dtype=jnp.int32), tq, -1)
    p_tiles = _tiles(p, tp, 0)
    p_ok = _tiles(valid, tp, False)
    p_ids = _tiles(jnp.arange(p.shape[0], dtype=jnp.int32), tp, -2)
    p_norm = jnp.sum(p_tiles * p_tiles, -1)
    inf = jnp.asarray(jnp.inf, q.dtype)

    def one_query_tile(args):
        qt, qid = args
        qn = jnp.sum(qt * qt, -1)

        def step(best, j):
            best_d, best_i = best
            d = _block(qt, qn, p_tiles[j], p_norm[j])
            bad = ~p_ok[j][None, :]
            if exclude_self:
                bad = bad | (qid[:, None] == p_ids[j][None, :])
            d = jnp.where(bad, inf, d)
            if k == 1:
                at = jnp.argmin(d, axis=1)
                cand_d = jnp.take_along_axis(d, at[:, None], 1)
                cand_i = p_ids[j][at][:, None]
            else:
                neg, at = lax.top_k(-d, k)
                cand_d, cand_i = -neg, p_ids[j][at]
            # Running best first: top_k keeps the earlier of equal keys, so ties go to the
            # lower point index, whatever the tiling.
            all_d = jnp.concatenate([best_d, cand_d], 1)
            all_i = jnp.concatenate([best_i, cand_i], 1)
            neg, at = lax.top_k(-all_d, k)
            return (-neg, jnp.take_along_axis(all_i, at, 1)), None

        init = (jnp.full((tq, k), inf), jnp.zeros((tq, k), jnp.int32))
        (_, idx), _ = lax.scan(step, init, jnp.arange(p_tiles.shape[0]))
        return idx

    idx = lax.map(one_query_tile, (q_tiles, q_ids))
    return idx.reshape(-1, k)[: q.shape[0]]


def _kdtree_host(points, queries, *, k: int, self_query: bool) -> np.ndarray:
    """The callback's host side; its inputs arrive as arrays of the callback runtime."""
    from scipy.spatial import cKDTree

    from .._points._neighbours import knn

    points = np.asarray(points, np.float64)
    if self_query:
        return knn(points, k=k, distances=False)[0]
    _, idx = cKDTree(points).query(np.asarray(queries, np.float64), k=k, workers=-1)
    return np.asarray(idx, np.int32).reshape(-1, k)


def kdtree_knn_indices(queries: Array, points: Array, *, k: int, exclude_self: bool) -> Array:
    """Same selection as `tiled_knn_indices` (all points valid), by SciPy's cKDTree on the host."""
    q = lax.stop_gradient(queries)
    p = lax.stop_gradient(points)
    shape = jax.ShapeDtypeStruct((q.shape[0], k), jnp.int32)
    host = partial(_kdtree_host, k=k, self_query=exclude_self)
    return jax.pure_callback(host, shape, p, q, vmap_method="sequential")


@partial(jax.jit, static_argnames=("k", "method", "tile"))
def knn_points(
    points: Float[ArrayLike, "N 3"],
    queries: Float[ArrayLike, "Q 3"] | None = None,
    *,
    k: int,
    valid: Bool[ArrayLike, N] | None = None,
    method: str = "tiled",
    tile: int = 1024,
) -> tuple[Int[Array, "Q k"], Float[Array, "Q k"]]:
    """Indices and squared distances of the k nearest points, nearest first (jit, vmap, grad).

    Args:
        points: [N, 3] positions searched.
        queries: [Q, 3] positions whose neighbours are wanted; None: the points themselves,
            and then a point is never its own neighbour (a duplicate of it at distance 0 may
            be), as `jaxsimp.knn` does.
        k: neighbours per query (static), 1 ≤ k ≤ N (≤ N − 1 without queries), e.g. 16.
        valid: optional bool [N]: only these points may be neighbours (padding masks);
            `method="tiled"` only.
        method: "tiled" (brute force in tile × tile blocks on the device, O(N·Q) work, memory
            bounded by the tile) or "kdtree" (SciPy cKDTree on the host through
            `jax.pure_callback`, O(N log N); the same neighbours as `jaxsimp.knn`).
        tile: rows and columns per distance block (static), e.g. 1024: a block is
            4·tile² bytes in float32.

    Returns: (indices int32 [Q, k], squared distances [Q, k] in the points' dtype). The
    distances are differentiable in `points` and `queries`; the indices are constants.
    """
    dtype = float_dtype(points) if queries is None else float_dtype(points, queries)
    p = jnp.asarray(points, dtype)
    self_query = queries is None
    q = p if self_query else jnp.asarray(queries, dtype)
    n = p.shape[0]
    if not 1 <= k <= n - int(self_query):
        raise ValueError(f"k must be in [1, {n - int(self_query)}] for {n} points, got {k}")
    if tile < 1:
        raise ValueError(f"tile must be ≥ 1, got {tile}")
    if method == "tiled":
        ok = jnp.ones(n, bool) if valid is None else jnp.asarray(valid, bool)
        idx = tiled_knn_indices(q, p, ok, k=k, tile=tile, exclude_self=self_query)
    elif method == "kdtree":
        if valid is not None:
            raise ValueError("valid is supported by method='tiled' only, got method='kdtree'")
        idx = kdtree_knn_indices(q, p, k=k, exclude_self=self_query)
    else:
        raise ValueError(f"method must be 'tiled' or 'kdtree', got {method!r}")
    diff = q[:, None, :] - p[idx]
    return idx, jnp.sum(diff * diff, -1)
