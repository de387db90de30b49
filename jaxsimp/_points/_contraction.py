"""DSO-aware point-pair contraction: a point-cloud simplification that keeps input points.

Every point starts with the plane quadric Q_i = mean over its neighbourhood (itself and its
k nearest neighbours j) of K_j = [n_j; −n_j·p_j][n_j; −n_j·p_j]ᵀ, the squared distance to the
local tangent planes. Contracting a pair (i, j) keeps one of the two input points, v, and
gives it Q_i + Q_j; its cost is vᵀ(Q_i + Q_j)v + β·R² (β = `uniformity`), R the merged cluster's
reach: max(r_v, |p_i − p_j| + r_lost), a bound on the distance from v to every input point it
stands for. On flat parts the plane term is 0 and the reach keeps the density even; on thin
parts (toes, ears) the plane term is small too, and the reach stops one point from swallowing
the whole feature (lower RMS and Hausdorff errors on the bunny and Armadillo than the pair
distance alone). Feature points are postponed: the cost is multiplied by 1 + w·F̃, where
F̃ ∈ [0, 1] is the larger of the pair's DSO feature strengths made dimensionless by the local
point spacing and scaled by their 90th percentile, and a pair that touches a feature keeps
its feature point.

Contraction runs in parallel rounds: the candidate pairs are the edges of the kNN graph, each
contraction handing the lost point's edges to its survivor (so a cluster's partners are the
clusters next to it); a pair is contracted when it is the cheapest pair of both its points, an
independent set (a matching), so one compiled pass over the edges decides a whole round
(`_contraction_kernel`). Rounds stop at the target count, or when no pair is cheaper than the
cost threshold (the thesis' "unique simplified model": one result per threshold, whatever the
order of the input). Costs are computed in units of the bounding-box diagonal, so thresholds
and β are scale free.

Based on: thesis §4.2 (DSO-aware pair contraction).
Based on: Garland & Heckbert 1997, "Surface simplification using quadric error metrics".
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from jaxtyping import Float, Int

from .._keys import unique_keys
from .._padding import CHUNK
from .._types import ArrayLike, Points
from ._neighbours import knn


@dataclasses.dataclass(frozen=True)
class ContractionResult:
    """Kept input indices `indices` int64 [M] (ascending), the number of `rounds` run and the
    largest contraction cost accepted (`max_cost`, in the unit of `contract`'s max_cost: a
    fraction of the squared bounding-box diagonal, e.g. 1e-6)."""

    indices: Int[np.ndarray, M]
    rounds: int
    max_cost: float


# The 10 distinct entries of a symmetric 4×4 matrix: ten numbers per point, so no [E, 4, 4]
# gather in a round (see _contraction_kernel).
_UPPER = np.triu_indices(4)


def plane_quadrics(
    points: Points, normals: Float[ArrayLike, "N 3"], neighbours: Int[ArrayLike, "N k"]
) -> Float[np.ndarray, "N 4 4"]:
    """Q_i [N, 4, 4]: mean plane quadric of the tangent planes of point i and its neighbours.

    points, normals: [N, 3] positions and oriented unit normals; neighbours: [N, k] indices of
    each point's k nearest others (e.g. the third output of `estimate_normals`). Q_i is in the
    points' squared unit (vᵀQ_i v: a mean squared distance to the planes).
    """
    upper = _plane_quadrics10(points, normals, neighbours)
    q = np.empty((upper.shape[0], 4, 4))
    q[:, _UPPER[0], _UPPER[1]] = upper
    q[:, _UPPER[1], _UPPER[0]] = upper
    return q


def _plane_quadrics10(
    points: Points, normals: ArrayLike, neighbours: ArrayLike
) -> Float[np.ndarray, "N 10"]:
    """The upper triangles of `plane_quadrics`: 80 bytes a point, not the 128 of a 4×4 (and
    of its full-size temporaries: 0.8 GB at 2 million points)."""
    x = np.asarray(points, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    plane = np.concatenate([n, -np.sum(n * x, axis=1, keepdims=True)], axis=1)
    k = np.empty((plane.shape[0], 10))
    for m, (r, c) in enumerate(zip(*_UPPER)):
        np.multiply(plane[:, r], plane[:, c], out=k[:, m])
    del plane
    nb = np.asarray(neighbours)
    q = np.empty_like(k)
    for s in range(
        0, k.shape[0], CHUNK
    ):  # row blocks, a neighbour column at a time: no [N, 10] temporary
        rows = slice(s, s + CHUNK)
        acc = k[rows].copy()
        for col in nb[rows].T:
            acc += k[col]
        q[rows] = acc
    q /= nb.shape[1] + 1
    return q


def contract(
    points: Points,
    normals: Float[ArrayLike, "N 3"],
    strength: Float[ArrayLike, N],
    *,
    target: int | None = None,
    max_cost: float | None = None,
    k: int = 8,
    neighbours: Int[ArrayLike, "N K"] | None = None,
    uniformity: float = 0.2,
    feature_weight: float = 1.0,
    progress: Callable[[int], None] | None = None,
) -> ContractionResult:
    """Contract point pairs until `target` points remain or no pair costs ≤ `max_cost`.

    points, normals: [N, 3] positions and oriented unit normals. strength: [N] DSO feature
    strength (1/length), e.g. `shape_operator(...).strength`. target: points to keep,
    1 ≤ target ≤ N, e.g. N // 10. max_cost: cost threshold as a fraction of the squared
    bounding-box diagonal, ≥ 0, e.g. 1e-6; with `target` too, whichever stops first.
    k: candidate partners per point per round, e.g. 8. neighbours: each point's nearest other
    points, nearest first, K ≥ k (e.g. the third output of `estimate_normals`; its first k
    columns are used), or None to search them. uniformity: β ≥ 0, weight of the squared reach
    of the merged cluster, e.g. 0.2. feature_weight: w ≥ 0, how strongly feature points are
    postponed, e.g. 1. progress: called with the number of points alive after each round.
    """
    x = np.asarray(points, dtype=np.float64)
    n = x.shape[0]
    _check_contract(n, target, max_cost, uniformity, feature_weight)
    # Work in units of the diagonal so that costs and β are scale free.
    xs, unit = _to_unit_diagonal(x)
    nb, spacing = _partners(xs, neighbours, k=min(k, n - 1))
    q10 = _plane_quadrics10(xs, normals, nb)
    feature = _feature_scores(strength, unit, spacing)
    alive, rounds, worst = _contract_rounds(
        xs,
        q10,
        feature,
        nb,
        target=1 if target is None else target,
        threshold=np.inf if max_cost is None else max_cost,
        uniformity=uniformity,
        feature_weight=feature_weight,
        progress=progress,
    )
    return ContractionResult(indices=np.flatnonzero(alive), rounds=rounds, max_cost=worst)


def _check_contract(n, target, max_cost, uniformity, feature_weight) -> None:
    if target is None and max_cost is None:
        raise ValueError("give target or max_cost")
    if target is not None and not 1 <= target <= n:
        raise ValueError(f"target must be in [1, {n}], got {target}")
    if max_cost is not None and not max_cost >= 0:
        raise ValueError(f"max_cost must be ≥ 0, got {max_cost}")
    if uniformity < 0 or feature_weight < 0:
        raise ValueError(
            f"uniformity and feature_weight must be ≥ 0, got {uniformity}, {feature_weight}"
        )


def _to_unit_diagonal(x: np.ndarray) -> tuple[np.ndarray, float]:
    """The points centred on their bounding box and divided by its diagonal, and the diagonal."""
    diag2 = float(np.sum((x.max(0) - x.min(0)) ** 2)) or 1.0
    centre = 0.5 * (x.max(0) + x.min(0))
    unit = np.sqrt(diag2)
    return (x - centre) / unit, unit


def _partners(xs: np.ndarray, neighbours, *, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Each point's k candidate partners [N, k] and their mean distance [N] (the spacing)."""
    n = xs.shape[0]
    if neighbours is None:
        nb, dist = knn(xs, k=k)
        return nb, dist.mean(axis=1)
    nb = np.asarray(neighbours)
    if nb.ndim != 2 or nb.shape[0] != n or nb.shape[1] < k:
        raise ValueError(f"neighbours must be [N={n}, K >= {k}], got shape {nb.shape}")
    nb = nb[:, :k]
    spacing = np.empty(n)
    for s in range(0, n, CHUNK):  # row blocks: no [N, k, 3] temporary
        rows = slice(s, s + CHUNK)
        spacing[rows] = np.linalg.norm(xs[nb[rows]] - xs[rows, None], axis=2).mean(axis=1)
    return nb, spacing


def _feature_scores(strength, unit: float, spacing: np.ndarray) -> np.ndarray:
    """F̃ ∈ [0, 1]: DSO strength made dimensionless by the spacing (`spacing` in units of the
    diagonal `unit`), over its 90th percentile."""
    dimless = np.asarray(strength, dtype=np.float64) * unit * spacing
    ref = np.quantile(dimless, 0.9) or 1.0
    return np.clip(dimless / ref, 0.0, 1.0)


def _contract_rounds(
    xs, q10, feature, nb, *, target, threshold, uniformity, feature_weight, progress
) -> tuple[np.ndarray, int, float]:
    """Matching rounds until `target` points are alive or no pair costs ≤ `threshold`: the
    alive mask, the rounds run and the largest cost accepted (q10, feature: updated in place)."""
    # Imported on first use: `import jaxsimp` does not pay numba's import.
    from ._contraction_kernel import contraction_round

    n = xs.shape[0]
    homog = np.concatenate([xs, np.ones((n, 1))], axis=1)
    # Candidate pairs: the kNN graph, each contraction moving the lost point's edges to its
    # survivor, so a cluster's partners are the clusters next to it.
    edge_i, edge_j = _dedup(
        np.arange(n, dtype=np.int32)[:, None], nb.astype(np.int32, copy=False), n
    )
    alive = np.ones(n, bool)
    radius = np.zeros(n)
    rounds, worst = 0, 0.0
    while alive.sum() > target and edge_i.size:
        sel, survivor, cost, reach = contraction_round(
            homog, q10, feature, radius, edge_i, edge_j, uniformity, feature_weight
        )
        sel, survivor, cost, reach = _admit(
            sel, survivor, cost, reach, threshold=threshold, excess=int(alive.sum()) - target
        )
        if sel.size == 0:
            break
        lost = np.where(survivor == edge_i[sel], edge_j[sel], edge_i[sel])
        # The survivor stands for both: summed quadric, the stronger feature, the merged reach.
        q10[survivor] += q10[lost]
        feature[survivor] = np.maximum(feature[survivor], feature[lost])
        radius[survivor] = reach
        worst = max(worst, float(cost.max()))
        edge_i, edge_j = _hand_over(edge_i, edge_j, survivor, lost, n)
        alive[lost] = False
        rounds += 1
        if progress is not None:
            progress(int(alive.sum()))
    return alive, rounds, worst


def _admit(sel, survivor, cost, reach, *, threshold, excess):
    """The round's pairs that cost ≤ threshold, at most `excess` of them (cheapest first)."""
    cheap = cost <= threshold
    sel, survivor, cost, reach = sel[cheap], survivor[cheap], cost[cheap], reach[cheap]
    if sel.size > excess:
        first = np.argsort(cost, kind="stable")[:excess]
        sel, survivor, cost, reach = sel[first], survivor[first], cost[first], reach[first]
    return sel, survivor, cost, reach


def _hand_over(edge_i, edge_j, survivor, lost, n):
    """The edges with each lost point renamed to its survivor (self loops and repeats gone)."""
    to = np.arange(n, dtype=np.int32)
    to[lost] = survivor
    return _dedup(to[edge_i], to[edge_j], n)


def _dedup(i: np.ndarray, j: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges (i < j) without self loops or repeats, in key order (int32 in, any
    broadcastable shapes; one int64 key array, deduplicated in place)."""
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    loop = lo == hi
    key = lo[~loop].astype(np.int64)
    del lo
    key *= n
    key += hi[~loop]
    del hi, loop
    key = unique_keys(key, in_place=True)
    # int32 halves the largest arrays of a round (n < 2^31 always here).
    return (key // n).astype(np.int32), (key % n).astype(np.int32)
