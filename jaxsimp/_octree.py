"""Octree point-cloud simplification by coplanarity (thesis §4.1).

The bounding cube is subdivided level by level. At each level one jitted kernel treats every
cell at once: segment sums over the active points grouped by cell give each cell's count,
centroid and covariance; a closed-form 3×3 eigen-solve gives the surface variation
σ = λ0/(λ0+λ1+λ2) (Pauly et al. 2002). A cell is *coplanar* when σ ≤ flatness f. A coplanar
cell stops and emits its *relevant point*, the input point closest to the centroid of the
cell's points (fig. 4.5b), unless it is a *near-surface* cell (§4.1.4): two sheets of the
surface (a thin part such as an ear) inside one cell. Those are found with auxiliary points
at the cell centre and its 8 corners: over a single sheet the sign of n_p · (q − p) is the
same for all points p of the cell for every auxiliary point q; over two facing sheets some q
sees both signs (and the oriented normals point both ways). Such
cells split further.

Dummy vertices (§4.1.5): a leaf much larger than its neighbours (a neighbour region that is
still subdivided two levels below it) would leave a hole in an interpolating reconstruction,
so each child of the leaf that touches such a region adds the relevant point of that child
as a dummy vertex (flagged, so a reconstruction can merge it away, §4.1.6).

Cells are returned in level order with their parent, so the octree is the LOD hierarchy of
§4.1.8 (depth-first and one-ring coplanar reduction).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._eigh3 import eigh3_smallest
from ._normals import surface_variation
from ._padding import bucket
from ._types import ArrayLike, Points

MAX_DEPTH = 21  # three 21-bit coordinates fill the 63 bits of an int64 key
_AUX = np.array([[0.5, 0.5, 0.5]] + [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], np.float32)
# |n·(q − p)| below this (in cell widths) is "on the plane" and carries no sign.
_SIGN_MARGIN = 0.1
# A sheet must hold at least this fraction of a cell's points (and one) to count.
_SHEET_FRACTION = 0.05
_FACE_STEPS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.int64)


@dataclasses.dataclass(frozen=True)
class OctreeCells:
    """Every cell the subdivision visited, parents before children (level order). C cells.

    Cell c at `level[c]` = L spans [origin + size·g/2^L, origin + size·(g+1)/2^L) with integer
    coordinates g = `coords()[c]` ∈ [0, 2^L)³, packed as `key[c]` = gx·2^42 + gy·2^21 + gz.

    Fields (NumPy arrays of length C):
        level int8; key int64; parent int32 (index of the parent cell, −1 for the root);
        relevant int32 (index into the input points of the point closest to the centroid of
        the cell's points, defined for inner cells too: the LOD representative); count int32
        (input points in the cell); variation float32 (σ); near_surface bool; leaf bool.
    Scalars: origin float64 [3] and size (edge of the root cube, input units).
    """

    level: Int[np.ndarray, "C"]
    key: Int[np.ndarray, "C"]
    parent: Int[np.ndarray, "C"]
    relevant: Int[np.ndarray, "C"]
    count: Int[np.ndarray, "C"]
    variation: Float[np.ndarray, "C"]
    near_surface: Bool[np.ndarray, "C"]
    leaf: Bool[np.ndarray, "C"]
    origin: Float[np.ndarray, "3"]
    size: float

    def coords(self) -> Int[np.ndarray, "C 3"]:
        """Integer cell coordinates at each cell's own level."""
        return _unpack(self.key)

    def centres(self) -> Float[np.ndarray, "C 3"]:
        """Cell centres in input units."""
        width = self.size / np.exp2(self.level.astype(np.float64))
        return self.origin + (self.coords() + 0.5) * width[:, None]


@dataclasses.dataclass(frozen=True)
class OctreeResult:
    """Kept points of the octree simplification: `indices` int64 [M] into the input (leaf
    relevant points first, in cell order, then dummy vertices), `dummy` bool [M] and the
    `cells` of the subdivision."""

    indices: Int[np.ndarray, "M"]
    dummy: Bool[np.ndarray, "M"]
    cells: OctreeCells


def _pack(g: np.ndarray) -> np.ndarray:
    return (g[..., 0] << 42) | (g[..., 1] << 21) | g[..., 2]


def _unpack(key: np.ndarray) -> np.ndarray:
    mask = (1 << 21) - 1
    return np.stack([(key >> 42) & mask, (key >> 21) & mask, key & mask], axis=-1)


@functools.partial(jax.jit, static_argnames=("num_cells",))
def _cell_stats(
    local: Float[Array, "B 3"],
    normals: Float[Array, "B 3"],
    seg: Int[Array, "B"],
    index: Int[Array, "B"],
    *,
    num_cells: int,
) -> tuple[Array, Array, Array, Array]:
    """Per cell: count, σ, relevant point (index) and near-surface flag.

    `local` holds each point in its own cell's unit cube (no float32 cancellation at depth);
    padded rows carry seg = num_cells − 1, a cell of their own that the caller drops.
    """
    count = jax.ops.segment_sum(jnp.ones(seg.shape, local.dtype), seg, num_cells)
    safe = jnp.maximum(count, 1.0)
    mean = jax.ops.segment_sum(local, seg, num_cells) / safe[:, None]
    c = local - mean[seg]
    cov = jax.ops.segment_sum(c[:, :, None] * c[:, None, :], seg, num_cells) / safe[:, None, None]
    lam, _ = eigh3_smallest(cov)
    sigma = surface_variation(lam)
    d2 = jnp.sum(c * c, axis=1)
    nearest = d2 <= jax.ops.segment_min(d2, seg, num_cells)[seg]
    relevant = jax.ops.segment_min(jnp.where(nearest, index, jnp.iinfo(index.dtype).max), seg, num_cells)
    side = normals @ jnp.asarray(_AUX).T - jnp.sum(normals * local, axis=1, keepdims=True)
    pos = jax.ops.segment_sum((side > _SIGN_MARGIN).astype(local.dtype), seg, num_cells)
    neg = jax.ops.segment_sum((side < -_SIGN_MARGIN).astype(local.dtype), seg, num_cells)
    # Facing sheets: normals on both sides of one point's normal (a PCA normal would not
    # do: a few nearly collinear points have an arbitrary one).
    row = jnp.arange(seg.shape[0], dtype=seg.dtype)
    first = jax.ops.segment_min(row, seg, num_cells)
    along = jnp.sum(normals * normals[first[seg]], axis=1)
    up = jax.ops.segment_sum((along > 0.5).astype(local.dtype), seg, num_cells)
    down = jax.ops.segment_sum((along < -0.5).astype(local.dtype), seg, num_cells)
    need = jnp.maximum(1.0, _SHEET_FRACTION * count)
    mixed = jnp.any((pos >= need[:, None]) & (neg >= need[:, None]), axis=1)
    near = mixed & (up >= need) & (down >= need)
    return count, sigma, relevant, near


def _stats(u: np.ndarray, normals: np.ndarray, members: np.ndarray, coords: np.ndarray, seg: np.ndarray, n_cells: int, level: int):
    """Run `_cell_stats` on padded copies; returns NumPy arrays of length n_cells."""
    n = members.shape[0]
    # One padded size for points and cells (there are never more cells than points, plus
    # the padding cell), so each level size costs one compile, shared by all inputs.
    b = nc = bucket(n + 1)
    local = np.zeros((b, 3), np.float32)
    local[:n] = u[members] * float(1 << level) - coords[seg]
    nrm = np.zeros((b, 3), np.float32)
    nrm[:n] = normals[members]
    s = np.full(b, nc - 1, np.int32)
    s[:n] = seg
    idx = np.zeros(b, np.int32)
    idx[:n] = members
    out = _cell_stats(local, nrm, s, idx, num_cells=nc)
    return [np.asarray(a)[:n_cells] for a in out]


def _group(g: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique cells of integer coords g [n, 3]: (keys [C], coords [C, 3], inverse [n])."""
    keys, first, inv = np.unique(_pack(g), return_index=True, return_inverse=True)
    return keys, g[first], inv.reshape(-1)


def _coords_at(u: np.ndarray, level: int) -> np.ndarray:
    side = 1 << level
    return np.minimum((u * side).astype(np.int64), side - 1)


def octree_simplify(
    points: Points,
    normals: Float[ArrayLike, "N 3"],
    *,
    flatness: float,
    max_depth: int = 12,
    min_depth: int = 2,
    near_surface: bool = True,
    dummies: bool = True,
) -> OctreeResult:
    """Simplify by coplanar octree cells; see the module docstring.

    Args:
        points: [N, 3] positions. normals: [N, 3] consistently oriented unit normals (used by
            the near-surface test only).
        flatness: f, the largest surface variation σ ∈ [0, 1/3] of a cell that may stop,
            e.g. 0.005 (smaller keeps more points).
        max_depth: deepest level, 1…21, e.g. 12 (cells there stop whatever σ is).
        min_depth: levels before which no cell stops, e.g. 2 (so a flat input keeps ≥ 16 cells'
            worth of points rather than 1).
        near_surface: split coplanar cells that hold two sheets (§4.1.4).
        dummies: add dummy vertices in leaves much larger than their neighbours (§4.1.5).
    """
    if not 0.0 <= flatness <= 1.0 / 3.0:
        raise ValueError(f"flatness must be in [0, 1/3], got {flatness}")
    if not 1 <= max_depth <= MAX_DEPTH:
        raise ValueError(f"max_depth must be in [1, {MAX_DEPTH}], got {max_depth}")
    if not 0 <= min_depth <= max_depth:
        raise ValueError(f"min_depth must be in [0, max_depth={max_depth}], got {min_depth}")
    x = np.asarray(points, dtype=np.float64)
    lo = x.min(axis=0)
    size = float((x.max(axis=0) - lo).max()) * (1 + 1e-6) or 1.0
    u = (x - lo) / size
    nrm = np.asarray(normals, dtype=np.float32)
    if not near_surface:
        nrm = np.zeros_like(nrm)

    members = np.arange(x.shape[0])
    keys, coords, seg = np.zeros(1, np.int64), np.zeros((1, 3), np.int64), np.zeros(x.shape[0], np.int64)
    parent = np.full(1, -1, np.int64)
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("level", "key", "parent", "relevant", "count", "variation", "near", "leaf")}
    leaf_members: list[tuple[int, np.ndarray]] = []  # (level, ids of the points in its leaves)
    offset = 0
    for level in range(max_depth + 1):
        n_cells = keys.shape[0]
        count, sigma, relevant, near = _stats(u, nrm, members, coords, seg, n_cells, level)
        stop = (sigma <= flatness) & ~near & (level >= min_depth)
        stop |= (count <= 1) | (level == max_depth)
        for name, value in (("level", np.full(n_cells, level, np.int8)), ("key", keys), ("parent", parent),
                            ("relevant", relevant), ("count", count), ("variation", sigma),
                            ("near", near), ("leaf", stop)):
            columns[name].append(value)
        in_leaf = stop[seg]
        leaf_members.append((level, members[in_leaf]))
        members = members[~in_leaf]
        if members.size == 0:
            break
        parent_of_point = offset + seg[~in_leaf]
        offset += n_cells
        keys, coords, seg = _group(_coords_at(u[members], level + 1))
        parent = np.zeros(keys.shape[0], np.int64)
        parent[seg] = parent_of_point

    cells = OctreeCells(
        level=np.concatenate(columns["level"]),
        key=np.concatenate(columns["key"]),
        parent=np.concatenate(columns["parent"]).astype(np.int32),
        relevant=np.concatenate(columns["relevant"]).astype(np.int32),
        count=np.concatenate(columns["count"]).astype(np.int32),
        variation=np.concatenate(columns["variation"]).astype(np.float32),
        near_surface=np.concatenate(columns["near"]),
        leaf=np.concatenate(columns["leaf"]),
        origin=lo,
        size=size,
    )
    kept = cells.relevant[cells.leaf].astype(np.int64)
    extra = _dummy_vertices(u, nrm, cells, leaf_members) if dummies else np.zeros(0, np.int64)
    extra = np.setdiff1d(extra, kept)
    return OctreeResult(
        indices=np.concatenate([kept, extra]),
        dummy=np.r_[np.zeros(kept.shape[0], bool), np.ones(extra.shape[0], bool)],
        cells=cells,
    )


def _dummy_vertices(u: np.ndarray, nrm: np.ndarray, cells: OctreeCells, leaf_members) -> np.ndarray:
    """Relevant points of the children of leaves that touch a region subdivided ≥ 2 levels deeper."""
    inner = ~cells.leaf
    out = []
    for level, pts in leaf_members:
        finer = np.sort(cells.key[inner & (cells.level == level + 1)])
        if finer.size == 0 or pts.size == 0:
            continue
        child = _coords_at(u[pts], level + 1)
        # Face neighbours of a point's child cell, outside the leaf itself (inside it every
        # child is empty or would have been a deeper leaf, never an inner cell).
        nb = child[:, None, :] + _FACE_STEPS[None]
        side = 1 << (level + 1)
        ok = np.all((nb >= 0) & (nb < side), axis=2)
        nb_keys = _pack(np.clip(nb, 0, side - 1))
        pos = np.minimum(np.searchsorted(finer, nb_keys), finer.size - 1)
        hit = ok & (finer[pos] == nb_keys)
        touching = hit.any(axis=1)
        if not touching.any():
            continue
        pts, child = pts[touching], child[touching]
        # Child cells are grouped per leaf by their level-(L+1) keys (unique across leaves).
        keys, coords, seg = _group(child)
        _, _, relevant, _ = _stats(u, nrm, pts, coords, seg, keys.shape[0], level + 1)
        out.append(relevant.astype(np.int64))
    return np.unique(np.concatenate(out)) if out else np.zeros(0, np.int64)
