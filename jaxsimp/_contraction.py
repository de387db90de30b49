"""DSO-aware point-pair contraction (thesis §4.2; Garland & Heckbert 1997, "Surface
simplification using quadric error metrics").

Every point starts with the plane quadric Q_i = mean over its neighbourhood (itself and its
k nearest neighbours j) of K_j = [n_j; −n_j·p_j][n_j; −n_j·p_j]ᵀ, the squared distance to the
local tangent planes. Contracting a pair (i, j) keeps one of the two input points, v, and
gives it Q_i + Q_j; its cost is vᵀ(Q_i + Q_j)v + β·|p_i − p_j|² (β = `uniformity`: on flat
parts the plane term is 0 and the distance term keeps the density even). Feature points are
postponed: the cost is multiplied by 1 + w·F̃, where F̃ ∈ [0, 1] is the larger of the pair's
DSO feature strengths made dimensionless by the local point spacing and scaled by their 90th
percentile, and a pair that touches a feature keeps its feature point.

Contraction runs in parallel rounds: the candidate pairs are the kNN edges among the points
still alive; a pair is contracted when it is the cheapest pair of both its points, an
independent set (a matching), so one vectorised kernel decides a whole round. Rounds stop at
the target count, or when no pair is cheaper than the cost threshold (the thesis' "unique
simplified model": one result per threshold, whatever the order of the input).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int
from scipy.spatial import cKDTree

from ._neighbours import knn
from ._padding import bucket
from ._types import ArrayLike, Points

_PAIR_BATCH = 1 << 15


@dataclasses.dataclass(frozen=True)
class ContractionResult:
    """Kept input indices `indices` int64 [M] (ascending), the number of `rounds` run and the
    largest contraction cost accepted (`max_cost`, in squared input units)."""

    indices: Int[np.ndarray, "M"]
    rounds: int
    max_cost: float


def plane_quadrics(points: Points, normals: Float[ArrayLike, "N 3"], neighbours: Int[ArrayLike, "N k"]) -> Float[np.ndarray, "N 4 4"]:
    """Q_i: mean plane quadric of the tangent planes of point i and its neighbours."""
    x = np.asarray(points, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    plane = np.concatenate([n, -np.sum(n * x, axis=1, keepdims=True)], axis=1)
    k = np.einsum("ni,nj->nij", plane, plane)
    nb = np.asarray(neighbours)
    q = k.copy()
    for col in nb.T:  # one neighbour column at a time: no [N, k, 4, 4] temporary
        q += k[col]
    return q / (nb.shape[1] + 1)


@functools.partial(jax.jit, static_argnames=("num_nodes",))
def _round(
    homog: Float[Array, "P 4"],
    quadric: Float[Array, "P 4 4"],
    feature: Float[Array, "P"],
    edge_i: Int[Array, "E"],
    edge_j: Int[Array, "E"],
    edge_ok: Array,
    uniformity: Array,
    feature_weight: Array,
    *,
    num_nodes: int,
) -> tuple[Array, Array, Array]:
    """One round: (selected edges [E] bool, survivor per edge [E], cost per edge [E])."""

    def pair_costs(ij: tuple[Array, Array]) -> tuple[Array, Array]:
        q = quadric[ij[0]] + quadric[ij[1]]
        a, b = homog[ij[0]], homog[ij[1]]
        return a @ q @ a, b @ q @ b

    # In batches: the summed quadrics of all pairs at once would be E·128 bytes (1 GB at a
    # million points).
    ci, cj = jax.lax.map(pair_costs, (edge_i, edge_j), batch_size=_PAIR_BATCH)
    pi, pj = homog[edge_i], homog[edge_j]
    fi, fj = feature[edge_i], feature[edge_j]
    # A feature point survives its pair; otherwise the cheaper position does.
    keep_i = jnp.where(jnp.abs(fi - fj) > 0.25, fi > fj, ci <= cj)
    plane = jnp.maximum(jnp.where(keep_i, ci, cj), 0.0)
    dist2 = jnp.sum((pi - pj) ** 2, axis=1)
    cost = plane + uniformity * dist2
    prio = jnp.where(edge_ok, cost * (1.0 + feature_weight * jnp.maximum(fi, fj)), jnp.inf)
    # Unique integer ranks make "cheapest pair of both its points" a proper matching.
    rank = jnp.zeros(prio.shape, jnp.int32).at[jnp.argsort(prio)].set(jnp.arange(prio.shape[0], dtype=jnp.int32))
    best = jnp.full(num_nodes, jnp.iinfo(jnp.int32).max, jnp.int32)
    best = best.at[edge_i].min(rank).at[edge_j].min(rank)
    selected = edge_ok & (best[edge_i] == rank) & (best[edge_j] == rank)
    return selected, jnp.where(keep_i, edge_i, edge_j), cost


def contract(
    points: Points,
    normals: Float[ArrayLike, "N 3"],
    strength: Float[ArrayLike, "N"],
    *,
    target: int | None = None,
    max_cost: float | None = None,
    k: int = 8,
    uniformity: float = 0.05,
    feature_weight: float = 1.0,
    progress: Callable[[int], None] | None = None,
) -> ContractionResult:
    """Contract point pairs until `target` points remain or no pair costs ≤ `max_cost`.

    Args:
        points, normals: [N, 3] positions and oriented unit normals.
        strength: [N] DSO feature strength (1/length), e.g. `shape_operator(...).strength`.
        target: points to keep, 1 ≤ target ≤ N, e.g. N // 10.
        max_cost: cost threshold as a fraction of the squared bounding-box diagonal, ≥ 0,
            e.g. 1e-6; with `target` too, whichever stops first.
        k: candidate partners per point per round, e.g. 8.
        uniformity: β ≥ 0, weight of the squared pair distance, e.g. 0.05.
        feature_weight: w ≥ 0, how strongly feature points are postponed, e.g. 1.
        progress: called with the number of points alive after each round.
    """
    x = np.asarray(points, dtype=np.float64)
    n = x.shape[0]
    if target is None and max_cost is None:
        raise ValueError("give target or max_cost")
    if target is not None and not 1 <= target <= n:
        raise ValueError(f"target must be in [1, {n}], got {target}")
    if max_cost is not None and not max_cost >= 0:
        raise ValueError(f"max_cost must be ≥ 0, got {max_cost}")
    if uniformity < 0 or feature_weight < 0:
        raise ValueError(f"uniformity and feature_weight must be ≥ 0, got {uniformity}, {feature_weight}")
    target = 1 if target is None else target
    diag2 = float(np.sum((x.max(0) - x.min(0)) ** 2)) or 1.0
    centre = 0.5 * (x.max(0) + x.min(0))
    # Work in units of the diagonal so that costs and β are scale free.
    unit = np.sqrt(diag2)
    xs = (x - centre) / unit
    nb, dist = knn(xs, k=min(k, n - 1))
    quadric = plane_quadrics(xs, normals, nb)
    dimless = np.asarray(strength, dtype=np.float64) * unit * dist.mean(axis=1)
    ref = np.quantile(dimless, 0.9) or 1.0
    feature = np.clip(dimless / ref, 0.0, 1.0)
    homog = np.concatenate([xs, np.ones((n, 1))], axis=1)
    threshold = np.inf if max_cost is None else max_cost
    alive = np.arange(n)
    rounds, worst = 0, 0.0
    while alive.size > target:
        sub = xs[alive]
        _, nbr = cKDTree(sub).query(sub, k=min(k, alive.size - 1) + 1, workers=-1)
        i = np.repeat(np.arange(alive.size), nbr.shape[1] - 1)
        j = nbr[:, 1:].reshape(-1)
        # A pair listed twice (each is the other's neighbour) needs no dedup: only its
        # lower-ranked copy can be the cheapest pair of both points.
        distinct = i != j
        i, j = i[distinct], j[distinct]
        e = i.size
        # Powers of two: the sizes shrink every round, and each new size would cost a compile.
        eb, pb = bucket(e, steps_log2=0), bucket(alive.size, steps_log2=0)
        ei = np.zeros(eb, np.int32)
        ej = np.zeros(eb, np.int32)
        ok = np.zeros(eb, bool)
        ei[:e], ej[:e], ok[:e] = i, j, True
        pad = pb - alive.size
        # vᵀQv of nearby planes cancels to ~1e-7 of |Q| in float32: the costs need float64.
        with jax.enable_x64(True):
            selected, survivor, cost = _round(
                np.pad(homog[alive], ((0, pad), (0, 0))),
                np.pad(quadric[alive], ((0, pad), (0, 0), (0, 0))),
                np.pad(feature[alive], (0, pad)),
                ei, ej, ok, np.float64(uniformity), np.float64(feature_weight), num_nodes=pb,
            )
        selected, survivor, cost = np.asarray(selected)[:e], np.asarray(survivor)[:e], np.asarray(cost)[:e]
        sel = np.nonzero(selected & (cost <= threshold))[0]
        if sel.size == 0:
            break
        excess = alive.size - target
        if sel.size > excess:
            sel = sel[np.argsort(cost[sel], kind="stable")[:excess]]
        si, sj, sv = ei[sel], ej[sel], survivor[sel]
        lost = np.where(sv == si, sj, si)
        quadric[alive[sv]] += quadric[alive[lost]]
        feature[alive[sv]] = np.maximum(feature[alive[sv]], feature[alive[lost]])
        worst = max(worst, float(cost[sel].max()))
        mask = np.ones(alive.size, bool)
        mask[lost] = False
        alive = alive[mask]
        rounds += 1
        if progress is not None:
            progress(int(alive.size))
    return ContractionResult(indices=np.sort(alive), rounds=rounds, max_cost=worst * diag2)
