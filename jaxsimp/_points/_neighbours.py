"""Point neighbourhoods: k nearest neighbours, the adaptive sphere of influence and
uniform-grid cells.

The spatial index is `scipy.spatial.cKDTree` on the host, on purpose: a kd-tree query is
O(N log N) and already multi-threaded C; a JAX grid search would need padded cells whose size
depends on the data, which jit cannot specialise once for all inputs.

Based on: thesis §3.1 (neighbourhoods and the sphere of influence).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Bool, Float, Int
from scipy.spatial import cKDTree

from .._types import ArrayLike, Points

_BLOCK = 1 << 17


def knn(
    points: Points, *, k: int, distances: bool = True
) -> tuple[Int[np.ndarray, "N k"], Float[np.ndarray, "N k"] | None]:
    """Indices and distances of the `k` nearest other points of every point, nearest first.

    points: [N, 3] positions. k: neighbours per point, 1 ≤ k < N, e.g. 16. distances: also
    return the distances (False: None in their place, and 8·N·k bytes less memory, e.g.
    256 MB at 2 million points and k = 16). Returns (indices int32 [N, k], distances float64
    [N, k]); a point is never its own neighbour (a duplicate of it at distance 0 may be).
    """
    x = np.asarray(points, dtype=np.float64)
    n = x.shape[0]
    if not 1 <= k < n:
        raise ValueError(f"k must be in [1, {n - 1}] for {n} points, got {k}")
    tree = cKDTree(x)
    out_idx = np.empty((n, k), np.int32)
    out_dist = np.empty((n, k) if distances else (0, k), np.float64)
    # Blocks of queries bound the float64/int64 temporaries at millions of points.
    for s in range(0, n, _BLOCK):
        rows = np.arange(s, min(n, s + _BLOCK))
        dist, idx = tree.query(x[rows], k=k + 1, workers=-1)
        if (idx[:, 0] == rows).all():
            out_idx[rows] = idx[:, 1:]
            if distances:
                out_dist[rows] = dist[:, 1:]
            continue
        # Usually column 0 is the point itself; with duplicates it may be a twin, so drop
        # the self entry wherever it is (or the farthest one where self was not returned).
        is_self = idx == rows[:, None]
        is_self[~is_self.any(axis=1), -1] = True
        keep = np.ones_like(is_self)
        keep[np.arange(rows.size), np.argmax(is_self, axis=1)] = False
        out_idx[rows] = idx[keep].reshape(rows.size, k)
        if distances:
            out_dist[rows] = dist[keep].reshape(rows.size, k)
    return out_idx, out_dist if distances else None


def adaptive_radius(points: Points, *, scale: float = 2.0, rank: int = 4) -> Float[np.ndarray, N]:
    """Radius [N] of each point's sphere of influence: `scale` × its `rank`-th neighbour's distance.

    points: [N, 3] positions, N > rank. scale: multiplier ≥ 0, e.g. 2.0 (the sphere then
    holds roughly 4·scale² neighbours on a surface). rank: which neighbour sets the scale,
    1 ≤ rank < N, e.g. 4 (the thesis uses the 4th-closest point).
    """
    if scale < 0:
        raise ValueError(f"scale must be ≥ 0, got {scale}")
    _, dist = knn(points, k=rank)
    return scale * dist[:, rank - 1]


def isolated_points(
    points: Points, neighbours: Int[ArrayLike, "N k"], *, factor: float = 10.0
) -> Bool[np.ndarray, N]:
    """Outliers bool [N]: points whose farthest listed neighbour is over `factor` × its median.

    A stray scanner return stands far out (92× on the bunny's range scans; the clean bunny and
    Armadillo peak at 1.5× and 2.0×, the range scans' next at 3.7×). points: [N, 3]
    positions. neighbours: [N, k] indices of each point's k nearest others, nearest first
    (`knn`). factor: > 1, e.g. 10.0. None are outliers where the median distance is 0 (a
    cloud of duplicates).
    """
    if not factor > 1:
        raise ValueError(f"factor must be > 1, got {factor}")
    x = np.asarray(points, dtype=np.float64)
    far = np.linalg.norm(x - x[np.asarray(neighbours)[:, -1]], axis=1)
    typical = float(np.median(far))
    return far > factor * typical if typical > 0 else np.zeros(x.shape[0], bool)


class FarPoints(NamedTuple):
    """Result of `far_points`: K far points, farthest first."""

    index: np.ndarray  # int64 [K, ndim − 1]: as np.argwhere gives it, (point,) or (frame, vertex)
    ratio: np.ndarray  # float64 [K]: distance from the centre over the median distance
    median: np.ndarray  # float64 [...]: each cloud's median distance from its centre


def far_points(points: ArrayLike, *, factor: float = 100.0) -> FarPoints:
    """Points over `factor` × the median distance from the centre of their cloud.

    One point far out sets a cloud's bounding box, so every quantity relative to it (an error
    target, a flatness, a pair cost) is set by that point and not by the shape; this is the
    statistic that says so. The centre is the per-axis median, not the mean, which the point
    itself drags along (one point at 1e5 among 100 at the origin moves the mean by 1e3).

    points: float [..., N, 3], a cloud [N, 3] or frames [F, V, 3] (each frame its own cloud).
    factor: > 1, e.g. 100.0. Returns `FarPoints`: their indices (int64 [K, ndim − 1], as
    `np.argwhere` gives them), their distance over their cloud's median, and the medians. None
    are far in a cloud whose median distance is 0 (over half its points coincide).
    """
    if not factor > 1:
        raise ValueError(f"factor must be > 1, got {factor}")
    x = np.asarray(points, dtype=np.float64)
    if x.ndim < 2 or x.shape[-1] != 3:
        raise ValueError(f"points must have shape [..., N, 3], got {x.shape}")
    # Squared distances, medians along the last axis: one pass each over the frames.
    diff = x - np.median(np.moveaxis(x, -1, -2), axis=-1)[..., None, :]
    d2 = np.einsum("...i,...i->...", diff, diff)
    m2 = np.median(d2, axis=-1)
    index = np.argwhere((d2 > factor**2 * m2[..., None]) & (m2[..., None] > 0))
    ratio = np.sqrt(d2[tuple(index.T)] / m2[tuple(index[:, :-1].T)])
    order = np.argsort(-ratio, kind="stable")
    return FarPoints(index[order].astype(np.int64), ratio[order], np.sqrt(m2))


def ball_neighbours(
    points: Points, radius: ArrayLike, *, k_max: int
) -> tuple[Int[np.ndarray, "N k"], np.ndarray]:
    """Neighbours of each point inside its own sphere (per-point `radius`), padded to `k_max`.

    Returns (indices int32 [N, k_max], valid bool [N, k_max]); invalid slots hold the point's
    own index so that gathers stay in range. The nearest `k_max` inside the sphere are kept.
    """
    x = np.asarray(points, dtype=np.float64)
    idx, dist = knn(x, k=min(k_max, x.shape[0] - 1))
    valid = dist <= np.asarray(radius, dtype=np.float64)[:, None]
    idx = np.where(valid, idx, np.arange(x.shape[0], dtype=np.int32)[:, None])
    return idx, valid


def grid_cells(
    points: Points, *, cell_size: float
) -> tuple[Int[np.ndarray, N], Int[np.ndarray, "N 3"]]:
    """Uniform-grid cell of every point: (dense cell id int64 [N], integer cell coords [N, 3]).

    Cells are `cell_size` wide (same unit as the points, > 0), anchored at the bounding-box
    minimum; ids number the occupied cells 0..C−1 in lexicographic order of their coordinates.
    """
    if not cell_size > 0:
        raise ValueError(f"cell_size must be > 0, got {cell_size}")
    x = np.asarray(points, dtype=np.float64)
    coords = np.floor((x - x.min(axis=0)) / cell_size).astype(np.int64)
    _, ids = np.unique(coords, axis=0, return_inverse=True)
    return ids.reshape(-1).astype(np.int64), coords
