"""Octree point-cloud simplification by coplanarity (thesis §4.1).

The bounding cube is subdivided level by level. Each cell's count, centroid and covariance
give its surface variation σ = λ0/(λ0+λ1+λ2) (Pauly et al. 2002). A cell is *coplanar* when
σ ≤ flatness f. A coplanar cell stops and emits its *relevant point*, the input point closest
to the centroid of the cell's points (fig. 4.5b), unless it is a *near-surface* cell (§4.1.4):
two sheets of the surface (a thin part such as an ear) inside one cell. Those are found with
auxiliary points at the cell centre and its 8 corners: over a single sheet the sign of
n_p · (q − p) is the same for all points p of the cell for every auxiliary point q; over two
facing sheets some q sees both signs (and the oriented normals point both ways). Such cells
split further.

Dummy vertices (§4.1.5): a leaf much larger than its neighbours (a neighbour region that is
still subdivided two levels below it) would leave a hole in an interpolating reconstruction,
so each child of the leaf that touches such a region adds the relevant point of that child
as a dummy vertex (flagged, so a reconstruction can merge it away, §4.1.6).

None of a cell's statistics depends on f, so the subdivision is computed once for every
flatness: the points are sorted by Morton code, so that every cell at every level is a run of
them, and each level's sums are `np.add.reduceat` over those runs (NumPy, no padding or
compile), or, with `backend="jax"`, the jitted segment sums of `_coplanarity` (the same σ
and relevant points; as fast at steady state on a CPU, plus a compile per padded level size,
so not the default: benchmarks/octree.py). A cell c then stops for
f ≥ t_c (t_c = σ_c, −∞ for forced stops, +∞ where it may not stop) and is visited for
f < m_c = min of t over its ancestors, so the points kept at any f — and the flatness that
keeps a target count — are read from those thresholds without subdividing again.

Cells are returned in level order with their parent, so the octree is the LOD hierarchy of
§4.1.8 (depth-first and one-ring coplanar reduction).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from jaxtyping import Bool, Float, Int

from .._padding import bucket, pad_rows
from .._types import ArrayLike, Points

BACKENDS = ("numpy", "jax")
MAX_DEPTH = 21  # three 21-bit coordinates fill the 63 bits of an int64 key
_AUX = np.array(
    [[0.5, 0.5, 0.5]] + [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], np.float64
)
# |n·(q − p)| below this (in cell widths) is "on the plane" and carries no sign.
_SIGN_MARGIN = 0.1
# A sheet must hold at least this fraction of a cell's points (and one) to count.
_SHEET_FRACTION = 0.05
_FACE_STEPS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.int64
)


@dataclasses.dataclass(frozen=True)
class OctreeCells:
    """Every cell the subdivision visited, parents before children (level order). C cells.

    Cell c at `level[c]` = L spans [origin + size·g/2^L, origin + size·(g+1)/2^L) with integer
    coordinates g = `coords()[c]` ∈ [0, 2^L)³, packed as `key[c]` = gx·2^42 + gy·2^21 + gz.

    Fields (NumPy arrays of length C):
        level int8; key int64; parent int32 (index of the parent cell, −1 for the root);
        relevant int32 (index into the input points of the point closest to the centroid of
        the cell's points, defined for inner cells too: the LOD representative); count int32
        (input points in the cell); variation float32 (σ); near_surface bool (two sheets;
        tested in every cell coplanar at the flatness used, the only ones it can split, and
        False where not tested); leaf bool.
    Scalars: origin float64 [3] and size (edge of the root cube, input units).
    """

    level: Int[np.ndarray, C]
    key: Int[np.ndarray, C]
    parent: Int[np.ndarray, C]
    relevant: Int[np.ndarray, C]
    count: Int[np.ndarray, C]
    variation: Float[np.ndarray, C]
    near_surface: Bool[np.ndarray, C]
    leaf: Bool[np.ndarray, C]
    origin: Float[np.ndarray, 3]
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

    indices: Int[np.ndarray, M]
    dummy: Bool[np.ndarray, M]
    cells: OctreeCells


def _pack(g: np.ndarray) -> np.ndarray:
    return (g[..., 0] << 42) | (g[..., 1] << 21) | g[..., 2]


def _unpack(key: np.ndarray) -> np.ndarray:
    mask = (1 << 21) - 1
    return np.stack([(key >> 42) & mask, (key >> 21) & mask, key & mask], axis=-1)


def _spread(v: np.ndarray) -> np.ndarray:
    """21-bit integers with two zero bits inserted after every bit (Morton interleave)."""
    v = v.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in (
        (32, 0x1F00000000FFFF),
        (16, 0x1F0000FF0000FF),
        (8, 0x100F00F00F00F00F),
        (4, 0x10C30C30C30C30C3),
        (2, 0x1249249249249249),
    ):
        v = (v | (v << np.uint64(shift))) & np.uint64(mask)
    return v


def _coords_at(u: np.ndarray, level: int) -> np.ndarray:
    side = 1 << level
    return np.minimum((u * side).astype(np.int64), side - 1)


def _unit_cube(points: Points) -> tuple[np.ndarray, np.ndarray, float]:
    """Points in the root cube's unit coordinates [0, 1)³, with its origin and edge."""
    x = np.asarray(points, dtype=np.float64)
    lo = x.min(axis=0)
    size = float((x.max(axis=0) - lo).max()) * (1 + 1e-6) or 1.0
    return (x - lo) / size, lo, size


def _variation(cov: np.ndarray) -> np.ndarray:
    """σ = λ0 / trace of symmetric 3×3 matrices given as [C, 6] (xx, yy, zz, xy, xz, yz),
    λ0 from the trigonometric solution of the characteristic cubic (Smith 1961)."""
    xx, yy, zz, xy, xz, yz = cov.T
    q = (xx + yy + zz) / 3.0
    p1 = xy * xy + xz * xz + yz * yz
    p = np.sqrt(((xx - q) ** 2 + (yy - q) ** 2 + (zz - q) ** 2 + 2.0 * p1) / 6.0)
    s = np.where(p > 0, p, 1.0)
    a, b, c, d, e, f = (xx - q) / s, (yy - q) / s, (zz - q) / s, xy / s, xz / s, yz / s
    r = np.clip(0.5 * (a * (b * c - f * f) - d * (d * c - f * e) + e * (d * f - b * e)), -1.0, 1.0)
    lam0 = np.where(p > 0, q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0 * np.pi / 3.0), q)
    total = 3.0 * q
    return np.where(total > 0, np.clip(lam0, 0.0, None) / np.where(total > 0, total, 1.0), 0.0)


def _level_stats(
    local: np.ndarray, idx: np.ndarray, count: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """σ and relevant point of cells that are consecutive runs of `count` (≥ 2) points with
    cell-local coordinates `local` and input indices `idx`."""
    starts = np.r_[0, np.cumsum(count)[:-1]]
    cnt = count.astype(np.float64)[:, None]
    c = local - np.repeat(np.add.reduceat(local, starts) / cnt, count, axis=0)
    prods = np.stack(
        [
            c[:, 0] * c[:, 0],
            c[:, 1] * c[:, 1],
            c[:, 2] * c[:, 2],
            c[:, 0] * c[:, 1],
            c[:, 0] * c[:, 2],
            c[:, 1] * c[:, 2],
        ],
        axis=1,
    )
    sigma = _variation(np.add.reduceat(prods, starts) / cnt)
    d2 = prods[:, :3].sum(axis=1)
    # Equidistant points (a two-point cell) go to the lower index, not to rounding.
    nearest = d2 <= np.repeat(np.minimum.reduceat(d2, starts), count) * (1 + 1e-9)
    return sigma, np.minimum.reduceat(np.where(nearest, idx, np.iinfo(idx.dtype).max), starts)


def _level_stats_jax(
    pos: np.ndarray, idx: np.ndarray, starts: np.ndarray, level: int
) -> tuple[np.ndarray, np.ndarray]:
    """σ and relevant point of every cell of a level (runs starting at `starts` of the points
    `pos`, in root unit coordinates, with input indices `idx`), by the jitted kernel of
    `_coplanarity`, in float64 as the NumPy path (one-point cells: σ 0, the point itself)."""
    import jax

    from ._coplanarity import cell_variation

    n = pos.shape[0]
    size = bucket(n)
    cells = np.zeros(size, np.int32)
    cells[starts[1:]] = 1
    cells = np.cumsum(cells, dtype=np.int32)
    cells[n:] = starts.size  # the padding rows: one cell of their own, dropped below
    with jax.enable_x64(True):
        sigma, relevant = cell_variation(
            pad_rows(pos, size),
            cells,
            pad_rows(idx.astype(np.int32), size),
            level=np.int32(level),
            # Far fewer cells than points above the finest levels: σ only where cells are.
            num_cells=bucket(starts.size + 1),
        )
        return np.asarray(sigma)[: starts.size], np.asarray(relevant)[: starts.size]


def _two_sheets(
    local: np.ndarray, nrm: np.ndarray, normals: np.ndarray, idx: np.ndarray, count: np.ndarray
) -> np.ndarray:
    """Near-surface flag of cells laid out as in `_level_stats`, from the points' oriented
    normals `nrm` (`normals`: all input normals, for each cell's lowest-index point)."""
    starts = np.r_[0, np.cumsum(count)[:-1]]
    need = np.maximum(1.0, _SHEET_FRACTION * count)
    # Facing sheets: normals on both sides of one point's normal (a PCA normal would not
    # do: a few nearly collinear points have an arbitrary one). Over one sheet no normal
    # turns back, so the auxiliary-point test below runs only where some do.
    first = normals[np.minimum.reduceat(idx, starts)]
    along = np.sum(nrm * np.repeat(first, count, axis=0), axis=1)
    sums = np.add.reduceat(np.stack([along > 0.5, along < -0.5], axis=1), starts, dtype=np.int32)
    both = (sums[:, 0] >= need) & (sums[:, 1] >= need)
    near = np.zeros(count.size, bool)
    if both.any():
        rows = np.repeat(both, count)
        side = nrm[rows] @ _AUX.T - np.sum(nrm[rows] * local[rows], axis=1, keepdims=True)
        k = _AUX.shape[0]
        sub = np.add.reduceat(
            np.concatenate([side > _SIGN_MARGIN, side < -_SIGN_MARGIN], axis=1),
            np.r_[0, np.cumsum(count[both])[:-1]],
            dtype=np.int32,
        )
        enough = need[both][:, None]
        near[both] = np.any((sub[:, :k] >= enough) & (sub[:, k:] >= enough), axis=1)
    return near


def _morton_order(u: np.ndarray, max_depth: int) -> tuple[np.ndarray, np.ndarray]:
    """Morton codes at `max_depth` (uint64), sorted, and the order of the points they sort."""
    code = _spread(_coords_at(u[:, 0], max_depth)) << np.uint64(2)
    code |= _spread(_coords_at(u[:, 1], max_depth)) << np.uint64(1)
    code |= _spread(_coords_at(u[:, 2], max_depth))
    order = np.argsort(code, kind="stable")
    return code[order], order


def spatial_order(points: Points, *, depth: int = 10) -> Int[np.ndarray, N]:
    """A permutation that puts the points in Morton order of a 2^depth grid over their
    bounding cube, so that points near in space are near in memory."""
    return _morton_order(_unit_cube(points)[0], depth)[1]


def occupancy(code: np.ndarray, max_depth: int) -> Int[np.ndarray, D]:
    """Occupied cells of the uniform grid at each level 0…max_depth, from sorted codes."""
    return np.array(
        [
            1 + np.count_nonzero(np.diff(code >> np.uint64(3 * (max_depth - lv))))
            for lv in range(max_depth + 1)
        ]
    )


@dataclasses.dataclass(frozen=True)
class _Tree:
    """Cells of the subdivision (level order, Morton order within a level), not yet cut at
    a flatness; fields as in `OctreeCells` (parent indexes this tree), plus each cell's
    Morton `code` at its level and the thresholds t (stops for f ≥ t) and m (visited for
    f < m) of the module docstring."""

    level: np.ndarray
    key: np.ndarray
    code: np.ndarray
    parent: np.ndarray
    relevant: np.ndarray
    count: np.ndarray
    variation: np.ndarray
    near_surface: np.ndarray
    t: np.ndarray
    m: np.ndarray
    origin: np.ndarray
    size: float


def _build(
    u: np.ndarray,
    lo: np.ndarray,
    size: float,
    normals: np.ndarray | None,
    code: np.ndarray,
    idx: np.ndarray,
    *,
    max_depth: int,
    min_depth: int,
    flatness: float | None = None,
    children_of_leaves: bool = True,
    backend: str = "numpy",
) -> _Tree:
    """Subdivide every cell of ≥ 2 points down to `max_depth` (`code`, `idx` from
    `_morton_order`); with a `flatness` only cells visited at it are subdivided (and, with
    `children_of_leaves`, the leaves one level further, for the dummy vertices).

    The near-surface test runs only where it decides something: in a cell that could stop
    by coplanarity for some f (σ_c < m_c, at a level in [min_depth, max_depth)), or at
    `flatness`.
    """
    n = u.shape[0]
    pos = u[idx]
    nrm = None if normals is None else normals[idx]
    up = np.full(n, -1, np.int64)  # each point's cell at the previous level
    bound = np.full(n, np.inf)  # min(t, m) of that cell: the m of its children
    columns: dict[str, list[np.ndarray]] = {
        k: []
        for k in (
            "level",
            "key",
            "code",
            "parent",
            "relevant",
            "count",
            "variation",
            "near",
            "t",
            "m",
        )
    }
    offset = 0
    for level in range(max_depth + 1):
        c = code >> np.uint64(3 * (max_depth - level))
        starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
        count = np.diff(np.r_[starts, c.size])
        coords = _coords_at(pos[starts], level)
        m = bound[starts]
        sigma = np.zeros(starts.size)
        relevant = idx[starts].astype(np.int64)
        near = np.zeros(starts.size, bool)
        multi = count >= 2
        if multi.any():
            if backend == "jax":
                sigma_all, relevant_all = _level_stats_jax(pos, idx, starts, level)
                sigma[multi], relevant[multi] = sigma_all[multi], relevant_all[multi]
            else:
                rows = np.repeat(multi, count)
                local = pos[rows] * float(1 << level) - np.repeat(
                    coords[multi], count[multi], axis=0
                )
                sigma[multi], relevant[multi] = _level_stats(local, idx[rows], count[multi])
            test = multi & (level >= min_depth) & (level < max_depth) & (sigma < m)
            if flatness is not None:
                test &= (sigma <= flatness) & (flatness < m)
            if nrm is not None and test.any():
                rows = np.repeat(test, count)
                local = pos[rows] * float(1 << level) - np.repeat(coords[test], count[test], axis=0)
                near[test] = _two_sheets(local, nrm[rows], normals, idx[rows], count[test])
        t = np.where(near | (level < min_depth), np.inf, sigma)
        t[~multi | (level == max_depth)] = -np.inf
        for name, value in (
            ("level", np.full(starts.size, level, np.int8)),
            ("key", _pack(coords)),
            ("code", c[starts]),
            ("parent", up[starts]),
            ("relevant", relevant),
            ("count", count),
            ("variation", sigma),
            ("near", near),
            ("t", t),
            ("m", m),
        ):
            columns[name].append(value)
        go = multi & (level < max_depth)
        if flatness is not None:
            go &= (flatness < m) & ((flatness < t) | children_of_leaves)
        keep = np.repeat(go, count)
        up = np.repeat(offset + np.arange(starts.size), count)[keep]
        bound = np.repeat(np.minimum(t, m), count)[keep]
        offset += starts.size
        code, pos, idx = code[keep], pos[keep], idx[keep]
        if nrm is not None:
            nrm = nrm[keep]
        if code.size == 0:
            break
    cat = {k: np.concatenate(v) for k, v in columns.items()}
    return _Tree(
        level=cat["level"],
        key=cat["key"],
        code=cat["code"],
        parent=cat["parent"],
        relevant=cat["relevant"],
        count=cat["count"],
        variation=cat["variation"],
        near_surface=cat["near"],
        t=cat["t"],
        m=cat["m"],
        origin=lo,
        size=size,
    )


def _neighbour_codes(code: np.ndarray, level: int) -> tuple[np.ndarray, np.ndarray]:
    """Morton codes of the 6 face neighbours [K, 6] at `level` and whether each is inside
    the root cube, by dilated-integer arithmetic on the interleaved bits."""
    ones = _spread(np.array([(1 << level) - 1]))[0]
    out, inside = [], []
    for axis in range(3):
        mask = ones << np.uint64(2 - axis)
        part, rest = code & mask, code & ~mask
        out.append((((part | ~mask) + np.uint64(1)) & mask) | rest)
        inside.append(part != mask)
        out.append(((part - np.uint64(1)) & mask) | rest)
        inside.append(part != 0)
    return np.stack(out, axis=1), np.stack(inside, axis=1)


class _Cut:
    """The octree of a `_Tree` at any flatness f: cell c is a leaf for t_c ≤ f < m_c, and the
    kept count (leaves plus dummy vertices) is a difference of two sorted searches."""

    def __init__(self, tree: _Tree, *, dummies: bool):
        self.tree = tree
        self.t, self.m = t, m = tree.t, tree.m
        starts, ends = [t], [m]
        # Child d of a leaf p is a dummy for t_p ≤ f < min(m_p, reach_d), where reach_d is the
        # largest f at which a face neighbour of d (same level) is still an inner cell.
        self.dummy_cells = np.zeros(0, np.int64)
        self.reach = np.zeros(0)
        if dummies:
            d = np.flatnonzero(tree.parent >= 0)
            p = tree.parent[d]
            d = d[(t[p] < m[p]) & (tree.relevant[d] != tree.relevant[p])]
            self.dummy_cells, self.reach = d, self._reach(d, np.minimum(t, m))
            p = tree.parent[d]
            starts.append(t[p])
            ends.append(np.minimum(m[p], self.reach))
        a, b = np.concatenate(starts), np.concatenate(ends)
        ok = a < b
        self.a, self.b = np.sort(a[ok]), np.sort(b[ok])

    def _reach(self, d: np.ndarray, inner_until: np.ndarray) -> np.ndarray:
        tree = self.tree
        reach = np.full(d.size, -np.inf)
        # Cells of one level are a contiguous run of the tree, sorted by code.
        first = np.searchsorted(tree.level, np.arange(int(tree.level.max()) + 2))
        for level in np.unique(tree.level[d]):
            lo, hi = first[level], first[level + 1]
            codes = tree.code[lo:hi]
            sel = np.flatnonzero(tree.level[d] == level)
            nb, inside = _neighbour_codes(tree.code[d[sel]], int(level))
            at = np.minimum(np.searchsorted(codes, nb), codes.size - 1)
            hit = inside & (codes[at] == nb)
            reach[sel] = np.where(hit, inner_until[lo + at], -np.inf).max(axis=1)
        return reach

    def count(self, flatness: float) -> int:
        """Points kept at `flatness` (leaves and dummy vertices)."""
        return int(
            np.searchsorted(self.a, flatness, side="right")
            - np.searchsorted(self.b, flatness, side="right")
        )

    def result(self, flatness: float) -> OctreeResult:
        tree, f = self.tree, flatness
        visited = np.flatnonzero(f < self.m)
        visited = visited[np.lexsort((tree.key[visited], tree.level[visited]))]
        new = np.full(tree.level.size, -1, np.int64)
        new[visited] = np.arange(visited.size)
        parent = tree.parent[visited]
        leaf = f >= self.t[visited]
        cells = OctreeCells(
            level=tree.level[visited],
            key=tree.key[visited],
            parent=np.where(parent >= 0, new[np.maximum(parent, 0)], -1).astype(np.int32),
            relevant=tree.relevant[visited].astype(np.int32),
            count=tree.count[visited].astype(np.int32),
            variation=tree.variation[visited].astype(np.float32),
            near_surface=tree.near_surface[visited],
            leaf=leaf,
            origin=tree.origin,
            size=tree.size,
        )
        kept = cells.relevant[leaf].astype(np.int64)
        d, p = self.dummy_cells, tree.parent[self.dummy_cells]
        extra = tree.relevant[d[(self.t[p] <= f) & (f < self.m[p]) & (f < self.reach)]]
        extra = np.setdiff1d(extra, kept)
        return OctreeResult(
            indices=np.concatenate([kept, extra]),
            dummy=np.r_[np.zeros(kept.shape[0], bool), np.ones(extra.shape[0], bool)],
            cells=cells,
        )


def octree_simplify(
    points: Points,
    normals: Float[ArrayLike, "N 3"],
    *,
    flatness: float,
    max_depth: int = 12,
    min_depth: int = 2,
    near_surface: bool = True,
    dummies: bool = True,
    backend: str = "numpy",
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
        backend: what computes each level's cell PCA: "numpy" (`np.add.reduceat` over the
            Morton runs) or "jax" (the jitted segment-sum kernel `cell_variation`); both in
            float64, the same kept points. "numpy" is the default: equal steady times on a
            CPU, and no compile (benchmarks/octree.py).
    """
    if not 0.0 <= flatness <= 1.0 / 3.0:
        raise ValueError(f"flatness must be in [0, 1/3], got {flatness}")
    _check_depths(max_depth, min_depth)
    _check_backend(backend)
    u, lo, size = _unit_cube(points)
    nrm = np.asarray(normals, dtype=np.float64) if near_surface else None
    code, idx = _morton_order(u, max_depth)
    tree = _build(
        u,
        lo,
        size,
        nrm,
        code,
        idx,
        max_depth=max_depth,
        min_depth=min_depth,
        flatness=flatness,
        children_of_leaves=dummies,
        backend=backend,
    )
    return _Cut(tree, dummies=dummies).result(flatness)


def _check_backend(backend: str) -> None:
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


def _check_depths(max_depth: int, min_depth: int) -> None:
    if not 1 <= max_depth <= MAX_DEPTH:
        raise ValueError(f"max_depth must be in [1, {MAX_DEPTH}], got {max_depth}")
    if not 0 <= min_depth <= max_depth:
        raise ValueError(f"min_depth must be in [0, max_depth={max_depth}], got {min_depth}")


def _base_depth(occupied: np.ndarray, budget: float) -> int:
    """Deepest level whose occupied cells (`occupied[L]` at level L) number at most `budget`
    (at least 2)."""
    depth = 2
    for level in range(3, occupied.size):
        if occupied[level] > budget:
            break
        depth = level
    return depth


def octree_for_target(
    points: Points,
    normals: Float[ArrayLike, "N 3"],
    *,
    target: int,
    base_share: float,
    max_depth: int,
    min_depth: int | None,
    near_surface: bool,
    dummies: bool,
    backend: str = "numpy",
) -> tuple[float, int, OctreeResult]:
    """Bisect log f so that the octree keeps the count closest to `target` (f in [1e-7, 1/3]).

    No cell stops above the deepest level with at most `base_share`·target occupied cells:
    a coverage floor (the largest leaf bounds the distance to the nearest kept point), with
    the rest of the budget spent where the surface is not coplanar. The subdivision is built
    once; each step of the bisection only reads the count at f from its thresholds.
    Returns (f, min_depth, result); options as in `octree_simplify`.
    """
    _check_depths(max_depth, 0)
    _check_backend(backend)
    u, lo, size = _unit_cube(points)
    code, idx = _morton_order(u, max_depth)
    if min_depth is None:
        min_depth = (
            _base_depth(occupancy(code, max_depth), base_share * target) if base_share > 0 else 2
        )
    _check_depths(max_depth, min_depth)
    nrm = np.asarray(normals, np.float64) if near_surface else None
    cut = _Cut(
        _build(
            u, lo, size, nrm, code, idx, max_depth=max_depth, min_depth=min_depth, backend=backend
        ),
        dummies=dummies,
    )
    lo_f, hi_f = math.log(1e-7), math.log(1.0 / 3.0)
    best_f, best_n = None, None
    for _ in range(24):
        f = math.exp(0.5 * (lo_f + hi_f))
        kept = cut.count(f)
        if best_n is None or abs(kept - target) < abs(best_n - target):
            best_f, best_n = f, kept
        if kept == target:
            break
        if kept > target:
            lo_f = math.log(f)
        else:
            hi_f = math.log(f)
        if hi_f - lo_f < 1e-4:
            break
    return best_f, min_depth, cut.result(best_f)
