"""Levels of detail from the octree and the reconstructed base mesh (thesis 4.1.8).

Two reductions of the finest simplified level, each a sequence of steps; level k is the point
set after k steps, so any count between the base and a handful of points can be extracted:

- "uniform", depth-first reduction: the deepest inner octree cells are collapsed first — all
  children of a cell give way to the cell's own relevant point (the input point closest to the
  centroid of its points). Cells of one depth go flattest first (surface variation σ). The
  density stays uniform across the surface.
- "feature", one-ring coplanar reduction: Garland & Heckbert (1997) pair contraction over the
  edges of the base mesh, each point carrying the plane quadric Q of its one-ring faces; the
  pair (p, q) costs Q*pq = Qp + Qq evaluated at the kept endpoint (points stay input points,
  so it is a half-edge collapse). Contraction runs in parallel rounds over a matching of
  locally cheapest edges. Flat regions thin out first, features keep their density.

The error of a level is the largest, over its points, RMS distance of the point to the planes
of the base faces it stands for (√(v̄ᵀQv̄ / w), w = number of planes), made non-decreasing
over the steps; a level can be asked for by count or by this error.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from jaxtyping import Float, Int

from .._points._octree import OctreeCells
from .._types import ArrayLike, Points
from ._reconstruct import Normals, reconstruct
from ._topology import Mesh, face_normals

ORDERS = ("uniform", "feature")


@dataclasses.dataclass(frozen=True)
class Hierarchy:
    """Levels 0 (finest, the base) … S (coarsest). E entries, each an input point alive over
    the steps born ≤ k < dies.

    Fields: order ("uniform" or "feature"); point_index int64 [E] (index into the input
    points); born, dies int64 [E]; counts int64 [S+1] (points in level k, non-increasing);
    errors float64 [S+1] (non-decreasing, input units)."""

    order: str
    point_index: Int[np.ndarray, " E"]
    born: Int[np.ndarray, " E"]
    dies: Int[np.ndarray, " E"]
    counts: Int[np.ndarray, " S"]
    errors: Float[np.ndarray, " S"]

    def step(self, *, count: int | None = None, max_error: float | None = None) -> int:
        """The level with at most `count` points (the finest such), or the coarsest level
        whose error is at most `max_error` (input units). Give exactly one."""
        if (count is None) == (max_error is None):
            raise ValueError("give exactly one of count and max_error")
        if count is not None:
            if count < 1:
                raise ValueError(f"count must be >= 1, got {count}")
            return (
                int(np.argmax(self.counts <= count))
                if np.any(self.counts <= count)
                else len(self.counts) - 1
            )
        if max_error < 0:
            raise ValueError(f"max_error must be >= 0, got {max_error}")
        return (
            int(np.searchsorted(self.errors, max_error, side="right") - 1)
            if self.errors[0] <= max_error
            else 0
        )

    def indices(self, step: int) -> Int[np.ndarray, " M"]:
        """Input-point indices of level `step`, sorted."""
        if not 0 <= step < len(self.counts):
            raise ValueError(f"step must be in [0, {len(self.counts) - 1}], got {step}")
        alive = (self.born <= step) & (step < self.dies)
        return np.unique(self.point_index[alive])


def vertex_quadrics(
    vertices: Float[ArrayLike, "V 3"], faces: Int[ArrayLike, "T 3"]
) -> tuple[np.ndarray, np.ndarray]:
    """Sum of the unit plane quadrics K = p pᵀ (p = [n, −n·x]) of each vertex's faces, float64
    [V, 4, 4], and the number of planes per vertex [V]."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    normal = face_normals(v, f)
    length = np.linalg.norm(normal, axis=1)
    ok = length > 0
    f, normal = f[ok], normal[ok] / length[ok, None]
    plane = np.concatenate([normal, -np.einsum("ij,ij->i", normal, v[f[:, 0]])[:, None]], axis=1)
    quadric = plane[:, :, None] * plane[:, None, :]
    q = np.zeros((len(v), 4, 4))
    w = np.zeros(len(v))
    for corner in range(3):
        np.add.at(q, f[:, corner], quadric)
        np.add.at(w, f[:, corner], 1.0)
    return q, w


def _rms_plane_distance(x: np.ndarray, q: np.ndarray, w: np.ndarray) -> np.ndarray:
    xh = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    return np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", xh, q, xh), 0.0) / np.maximum(w, 1.0))


def _finish(order, point_index, born, dies, event_step, event_error) -> Hierarchy:
    """Counts per level from the lifetimes; errors per level from (step, error) events."""
    never = np.iinfo(np.int64).max
    n_steps = int(max(born.max(), np.where(dies < never, dies, 0).max())) + 1
    dies = np.minimum(dies, n_steps)
    counts = np.cumsum(np.bincount(born, minlength=n_steps + 1)[:n_steps]) - np.cumsum(
        np.bincount(dies, minlength=n_steps + 1)[:n_steps]
    )
    step_error = np.zeros(n_steps)
    np.maximum.at(step_error, event_step, event_error)
    return Hierarchy(
        order,
        point_index.astype(np.int64),
        born.astype(np.int64),
        dies.astype(np.int64),
        counts.astype(np.int64),
        np.maximum.accumulate(step_error),
    )


def depth_first_hierarchy(
    points: Points, cells: OctreeCells, base: Mesh, base_index: Int[ArrayLike, " M"]
) -> Hierarchy:
    """Depth-first reduction of the octree `cells` (from `octree_simplify`) of `points`.

    base: the reconstructed base level, its vertex i being input point base_index[i]; these
    must be the relevant points of the octree leaves in cell order (the non-dummy part of
    `OctreeResult.indices` or of `Simplified.indices`)."""
    x = np.asarray(points, dtype=np.float64)
    base_index = np.asarray(base_index, dtype=np.int64)
    leaf = np.flatnonzero(cells.leaf)
    if len(leaf) != len(base_index) or not np.array_equal(cells.relevant[leaf], base_index):
        raise ValueError(
            "base_index must be the relevant points of the octree leaves, in cell order"
        )
    n_cells = len(cells.level)
    q = np.zeros((n_cells, 4, 4))
    w = np.zeros(n_cells)
    q[leaf], w[leaf] = vertex_quadrics(base.vertices, base.faces)
    level = cells.level.astype(np.int64)
    for depth in range(int(level.max()), 0, -1):
        at = np.flatnonzero(level == depth)
        np.add.at(q, cells.parent[at], q[at])
        np.add.at(w, cells.parent[at], w[at])
    inner = np.flatnonzero(~cells.leaf)
    order = inner[np.lexsort((cells.variation[inner], -level[inner]))]
    collapse_step = np.full(n_cells, 0, dtype=np.int64)
    collapse_step[order] = np.arange(1, len(order) + 1)
    never = np.iinfo(np.int64).max
    parent = cells.parent.astype(np.int64)
    dies = np.where(parent >= 0, collapse_step[np.maximum(parent, 0)], never)
    error = _rms_plane_distance(x[cells.relevant], q, w)
    return _finish("uniform", cells.relevant, collapse_step, dies, collapse_step, error)


def one_ring_hierarchy(
    base: Mesh, base_index: Int[ArrayLike, " M"], *, min_points: int = 4
) -> Hierarchy:
    """One-ring coplanar reduction of the base mesh; point i is input point base_index[i].
    Stops at `min_points` points (≥ 4, e.g. 4) or when no edge is left."""
    if min_points < 4:
        raise ValueError(f"min_points must be >= 4, got {min_points}")
    v = np.asarray(base.vertices, dtype=np.float64)
    n = len(v)
    q, w = vertex_quadrics(v, base.faces)
    f = np.asarray(base.faces, dtype=np.int64)
    edges = np.unique(np.sort(np.stack([f, np.roll(f, -1, 1)], -1).reshape(-1, 2), axis=1), axis=0)
    never = np.iinfo(np.int64).max
    dies = np.full(n, never, dtype=np.int64)
    error = np.zeros(n)
    alive, step = n, 0
    rng = np.random.default_rng(0)
    while alive > min_points and len(edges):
        keep, drop, cost = _cheapest_direction(v, q, w, edges)
        # Ties (flat regions cost exactly 0) are broken at random: by edge index they would
        # chain, and only one edge per chain would be a local minimum.
        rank = np.empty(len(edges), dtype=np.int64)
        rank[np.lexsort((rng.permutation(len(edges)), cost))] = np.arange(len(edges))
        best = np.full(n, never, dtype=np.int64)
        np.minimum.at(best, edges[:, 0], rank)
        np.minimum.at(best, edges[:, 1], rank)
        chosen = np.flatnonzero((best[edges[:, 0]] == rank) & (best[edges[:, 1]] == rank))
        chosen = chosen[np.argsort(rank[chosen])]
        # A matching has a locally cheapest edge in every region, flat or not; taking only
        # those among the cheapest tenth of all edges keeps the order close to the sequential
        # greedy one (flat regions first, features last).
        cheap = chosen[cost[chosen] <= np.quantile(cost, 0.1)]
        chosen = (cheap if len(cheap) else chosen[:1])[: alive - min_points]
        keep, drop = keep[chosen], drop[chosen]
        dies[drop] = step + 1 + np.arange(len(chosen))
        q[keep] += q[drop]
        w[keep] += w[drop]
        error[drop] = cost[chosen]
        step += len(chosen)
        alive -= len(chosen)
        target = np.arange(n)
        target[drop] = keep
        edges = np.sort(target[edges], axis=1)
        edges = np.unique(edges[edges[:, 0] != edges[:, 1]], axis=0)
    dropped = dies < never
    # Dropping q into p is the step where p's region grows by q's: its cost counts there.
    return _finish(
        "feature",
        np.asarray(base_index, dtype=np.int64),
        np.zeros(n, dtype=np.int64),
        dies,
        np.r_[0, dies[dropped]],
        np.r_[0.0, error[dropped]],
    )


def _cheapest_direction(v, q, w, edges):
    a, b = edges[:, 0], edges[:, 1]
    merged = q[a] + q[b]
    weight = np.maximum(w[a] + w[b], 1.0)
    cost_keep_a = _rms_plane_distance(v[a], merged, weight)
    cost_keep_b = _rms_plane_distance(v[b], merged, weight)
    keep_a = cost_keep_a <= cost_keep_b
    return (
        np.where(keep_a, a, b),
        np.where(keep_a, b, a),
        np.where(keep_a, cost_keep_a, cost_keep_b),
    )


def level_meshes(
    points: Points, normals: Normals, hierarchy: Hierarchy, steps: list[int], **options
) -> list[tuple[np.ndarray, Mesh]]:
    """Reconstruct each requested level: [(input-point indices, Mesh over those points)].
    `options` go to `reconstruct` (e.g. k=16)."""
    x = np.asarray(points)
    n = np.asarray(normals)
    out = []
    for step in steps:
        idx = hierarchy.indices(step)
        out.append((idx, reconstruct(x[idx], n[idx], **options)))
    return out
