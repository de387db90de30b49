"""Chamfer distance between batches of point clouds, with PyTorch3D's definition.

For clouds x [N, 3] and y [M, 3]: cham_x(i) = min_j ‖x_i − y_j‖² (squared Euclidean),
cham_y(j) = min_i ‖y_j − x_i‖²; the point reduction ("mean" by default) averages each over
the valid points of its cloud, the batch reduction ("mean") averages over the batch (or
divides by the sum of `weights`), and the distance is the sum of both directions (x → y
only with `single_directional=True`). Padded batches carry bool masks instead of
PyTorch3D's lengths; masked points are neither queried nor matched.

Memory is bounded: the nearest neighbours of both directions are found in one pass over
tile × tile blocks of squared distances (`lax.scan` over tiles of x, an inner scan over
tiles of y, carrying the running minima of both sides), with no gradient; the loss is then
recomputed from the matched pairs, so memory is O(N + M) plus one block, forward and
backward. The gradient is the gradient at the argmin, as in PyTorch3D. `method="kdtree"`
finds the same pairs with SciPy's cKDTree on the host (`jax.pure_callback`), for large
clouds on a CPU, where the O(N·M) search is slow.

Based on: Fan, Su & Guibas 2017 ("A Point Set Generation Network for 3D Object
Reconstruction from a Single Image", the chamfer loss); PyTorch3D `chamfer_distance`
(Ravi et al. 2020), whose reductions and defaults are kept.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Bool, Float

from .._types import ArrayLike
from ._knn import _block, _tiles
from ._safe import float_dtype, safe_divide

_POINT_REDUCTIONS = ("mean", "sum", "max", None)
_BATCH_REDUCTIONS = ("mean", "sum", None)


def nearest_both(x: Array, y: Array, x_ok: Array, y_ok: Array, *, tile: int) -> tuple[Array, Array]:
    """(nearest valid y of every x [N], nearest valid x of every y [M]) in one tiled pass."""
    x = lax.stop_gradient(x)
    y = lax.stop_gradient(y)
    centre = jnp.sum(jnp.where(y_ok[:, None], y, 0), 0) / jnp.maximum(jnp.sum(y_ok), 1)
    x, y = x - centre, y - centre
    tx, ty = min(tile, x.shape[0]), min(tile, y.shape[0])
    inf = jnp.asarray(jnp.inf, x.dtype)
    # Masked points get an infinite squared norm: every distance to them is inf.
    x_t, y_t = _tiles(x, tx, 0), _tiles(y, ty, 0)
    xn = jnp.where(_tiles(x_ok, tx, False), jnp.sum(x_t * x_t, -1), inf)
    yn = jnp.where(_tiles(y_ok, ty, False), jnp.sum(y_t * y_t, -1), inf)
    n_x, n_y = x_t.shape[0], y_t.shape[0]

    def x_step(col, i):
        def y_step(carry, j):
            row_d, row_i, col_d, col_i = carry
            d = _block(x_t[i], xn[i], y_t[j], yn[j])
            dmin, at = jnp.min(d, axis=1), jnp.argmin(d, axis=1).astype(jnp.int32)
            better = dmin < row_d  # strict: ties keep the earlier (lower-index) tile
            row_d = jnp.where(better, dmin, row_d)
            row_i = jnp.where(better, j * ty + at, row_i)
            dmin, at = jnp.min(d, axis=0), jnp.argmin(d, axis=0).astype(jnp.int32)
            old_d = lax.dynamic_slice(col_d, (j * ty,), (ty,))
            old_i = lax.dynamic_slice(col_i, (j * ty,), (ty,))
            better = dmin < old_d
            col_d = lax.dynamic_update_slice(col_d, jnp.where(better, dmin, old_d), (j * ty,))
            col_i = lax.dynamic_update_slice(
                col_i, jnp.where(better, i * tx + at, old_i), (j * ty,)
            )
            return (row_d, row_i, col_d, col_i), None

        init = (jnp.full(tx, inf), jnp.zeros(tx, jnp.int32), *col)
        (_, row_i, col_d, col_i), _ = lax.scan(y_step, init, jnp.arange(n_y, dtype=jnp.int32))
        return (col_d, col_i), row_i

    col0 = (jnp.full(n_y * ty, inf), jnp.zeros(n_y * ty, jnp.int32))
    (_, col_i), row_i = lax.scan(x_step, col0, jnp.arange(n_x, dtype=jnp.int32))
    return row_i.reshape(-1)[: x.shape[0]], col_i[: y.shape[0]]


def _nearest_host(x, y, x_ok, y_ok):
    """cKDTree over each cloud's valid points; indices into the padded arrays."""
    from scipy.spatial import cKDTree

    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    x_ok, y_ok = np.asarray(x_ok, bool), np.asarray(y_ok, bool)
    ix, iy = np.zeros(len(x), np.int32), np.zeros(len(y), np.int32)
    xs, ys = np.flatnonzero(x_ok), np.flatnonzero(y_ok)
    if xs.size and ys.size:
        ix[xs] = ys[cKDTree(y[ys]).query(x[xs], k=1, workers=-1)[1]]
        iy[ys] = xs[cKDTree(x[xs]).query(y[ys], k=1, workers=-1)[1]]
    return ix, iy


def _nearest_kdtree(x, y, x_ok, y_ok):
    shapes = (
        jax.ShapeDtypeStruct(x.shape[:1], jnp.int32),
        jax.ShapeDtypeStruct(y.shape[:1], jnp.int32),
    )
    args = [lax.stop_gradient(a) for a in (x, y)] + [x_ok, y_ok]
    return jax.pure_callback(_nearest_host, shapes, *args, vmap_method="sequential")


def _one_pair(x, y, x_ok, y_ok, tile, method):
    if method == "kdtree":
        ix, iy = _nearest_kdtree(x, y, x_ok, y_ok)
    else:
        ix, iy = nearest_both(x, y, x_ok, y_ok, tile=tile)
    dx = jnp.sum((x - y[ix]) ** 2, -1)
    dy = jnp.sum((y - x[iy]) ** 2, -1)
    return jnp.where(x_ok, dx, 0), jnp.where(y_ok, dy, 0)


@partial(jax.jit, static_argnames=("tile", "method"))
def _pair_distances(x: Array, y: Array, x_ok: Array, y_ok: Array, *, tile: int, method: str):
    """Per-point squared distances to the other cloud, [B, N] and [B, M] (0 where masked)."""
    return jax.vmap(partial(_one_pair, tile=tile, method=method))(x, y, x_ok, y_ok)


def _reduce_points(d: Array, ok: Array, how: str) -> Array:
    if how == "max":
        return jnp.max(d, axis=-1)
    total = jnp.sum(d, axis=-1)
    return safe_divide(total, jnp.sum(ok, axis=-1).astype(d.dtype)) if how == "mean" else total


def chamfer_distance(
    x: Float[ArrayLike, "*B N 3"],
    y: Float[ArrayLike, "*B M 3"],
    *,
    x_mask: Bool[ArrayLike, "*B N"] | None = None,
    y_mask: Bool[ArrayLike, "*B M"] | None = None,
    weights: Float[ArrayLike, "*B"] | None = None,
    point_reduction: str | None = "mean",
    batch_reduction: str | None = "mean",
    single_directional: bool = False,
    tile: int = 1024,
    method: str = "tiled",
) -> Float[Array, "*C"] | tuple[Float[Array, "*B N"], Float[Array, "*B M"]]:
    """Chamfer distance (squared Euclidean, PyTorch3D's definition; jit, vmap, grad).

    Args:
        x: [B, N, 3] clouds, or one cloud [N, 3] (a batch of one).
        y: [B, M, 3] clouds (same B), or one cloud [M, 3].
        x_mask, y_mask: optional bool [B, N] / [B, M], True = a real point (padded batches;
            PyTorch3D's `x_lengths` is `arange(N) < lengths[:, None]`).
        weights: optional [B] non-negative weights of the batch elements.
        point_reduction: "mean" (default; over each cloud's valid points), "sum", "max", or
            None: then the per-point squared distances (x → y [B, N], y → x [B, M]; 0 at
            masked points) are returned and the batch reduction is not applied.
        batch_reduction: "mean" (default: sum / B, or / Σ weights), "sum", or None (per
            batch element [B]; a scalar for unbatched input).
        single_directional: only x → y (PyTorch3D's `single_directional`).
        tile: rows and columns per distance block (static), e.g. 1024 (4 MB in float32).
        method: "tiled" (default: the brute-force search above, on the device, O(N·M)
            work) or "kdtree" (the nearest neighbours from SciPy's cKDTree on the host
            through `jax.pure_callback`, O((N + M) log), e.g. for large clouds on a CPU;
            the same loss and gradient, up to ties).

    The tiled search is jitted once per shape and tile; the reductions around it are plain
    `jax.numpy`, so other reduction options cost no compile.

    Returns: the loss, in the dtype of x and y (float64 stays float64 under x64).
    """
    if point_reduction not in _POINT_REDUCTIONS:
        raise ValueError(
            f"point_reduction must be one of {_POINT_REDUCTIONS}, got {point_reduction!r}"
        )
    if batch_reduction not in _BATCH_REDUCTIONS:
        raise ValueError(
            f"batch_reduction must be one of {_BATCH_REDUCTIONS}, got {batch_reduction!r}"
        )
    if tile < 1:
        raise ValueError(f"tile must be ≥ 1, got {tile}")
    if method not in ("tiled", "kdtree"):
        raise ValueError(f"method must be 'tiled' or 'kdtree', got {method!r}")
    dtype = float_dtype(x, y)
    xs, ys = jnp.asarray(x, dtype), jnp.asarray(y, dtype)
    if xs.ndim != ys.ndim or xs.ndim not in (2, 3) or xs.shape[:-2] != ys.shape[:-2]:
        raise ValueError(
            "x and y must be [N, 3] and [M, 3] or [B, N, 3] and [B, M, 3], "
            f"got {xs.shape} and {ys.shape}"
        )
    batched = xs.ndim == 3
    if not batched:
        xs, ys = xs[None], ys[None]
    x_ok = (
        jnp.ones(xs.shape[:2], bool)
        if x_mask is None
        else jnp.asarray(x_mask, bool).reshape(xs.shape[:2])
    )
    y_ok = (
        jnp.ones(ys.shape[:2], bool)
        if y_mask is None
        else jnp.asarray(y_mask, bool).reshape(ys.shape[:2])
    )
    dx, dy = _pair_distances(xs, ys, x_ok, y_ok, tile=tile, method=method)
    w = None if weights is None else jnp.asarray(weights, dtype).reshape(xs.shape[0])
    if w is not None:
        dx, dy = dx * w[:, None], dy * w[:, None]
    if point_reduction is None:
        return (dx, dy) if batched else (dx[0], dy[0])
    cham = _reduce_points(dx, x_ok, point_reduction)
    if not single_directional:
        cham = cham + _reduce_points(dy, y_ok, point_reduction)
    if batch_reduction is None:
        return cham if batched else cham[0]
    total = jnp.sum(cham)
    if batch_reduction == "sum":
        return total
    return safe_divide(total, jnp.sum(w)) if w is not None else total / cham.shape[0]
