"""Public point-cloud simplification: `simplify(points, method="octree" | "dso", ...)`.

Pipeline: check the cloud → Morton order (locality for every gather) → kNN → PCA normals and
MST orientation (every point: the octree's near-surface test reads them in every cell it
tests) → drop isolated points → the chosen method (octree coplanarity,
thesis §4.1, whose flatness search builds the subdivision once; or DSO of every point and
DSO-aware pair contraction, §4.2) → the DSO of the kept points → a frozen result.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from jaxtyping import Bool, Float, Int

from .._errors import PointCloudError
from .._padding import bucket, map_rows, pad_rows
from .._types import ArrayLike
from ._contraction import contract
from ._dso import shape_operator
from ._neighbours import isolated_points, knn
from ._normals import estimate_normals
from ._octree import OctreeCells, octree_for_target, octree_simplify, spatial_order

METHODS = ("octree", "dso")
# Relative second PCA eigenvalue below which a cloud is a line (no surface to simplify).
_COLLINEAR = 1e-10


@dataclasses.dataclass(frozen=True)
class Simplified:
    """Result of `simplify`. M kept points.

    Fields:
        indices int64 [M]: kept input points (each output point *is* an input point).
        points float32 [M, 3]; normals float32 [M, 3]: oriented unit normals of the kept points.
        dso float32 [M]: DSO feature strength (1/length); k1, k2 float32 [M]: principal
            curvatures (k1 ≥ k2, positive where the surface bends away from the normal).
        dummy bool [M]: dummy vertices of the octree (§4.1.5; always False for "dso").
        cells: the octree (`OctreeCells`) for method "octree", else None.
        input_normals float32 [N, 3]: the oriented unit normals of every input point (e.g. for
            `fit_vertices`, so it estimates none).
        isolated int64 [K]: input points dropped as outliers before either method ran
            (`isolation`); never kept.
        method, flatness and min_depth (octree: the f and first stopping level used; pass
        both back to `simplify` to repeat the result without the search), max_cost (dso: largest accepted pair cost,
        squared input units), input_count.
    """

    indices: Int[np.ndarray, M]
    points: Float[np.ndarray, "M 3"]
    normals: Float[np.ndarray, "M 3"]
    dso: Float[np.ndarray, M]
    k1: Float[np.ndarray, M]
    k2: Float[np.ndarray, M]
    dummy: Bool[np.ndarray, M]
    cells: OctreeCells | None
    input_normals: Float[np.ndarray, "N 3"]
    isolated: Int[np.ndarray, K]
    method: str
    flatness: float | None
    min_depth: int | None
    max_cost: float | None
    input_count: int


def check_points(points: ArrayLike, *, name: str = "points") -> Float[np.ndarray, "N 3"]:
    """The cloud as float32 [N, 3], or PointCloudError naming what is wrong with it."""
    x = np.asarray(points)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"{name} must have shape [N, 3], got {x.shape}")
    if x.shape[0] == 0:
        raise PointCloudError(f"{name} is empty (0 points)")
    bad = ~np.isfinite(x).all(axis=1)
    if bad.any():
        raise PointCloudError(
            f"{name} has {int(bad.sum())} non-finite (NaN/Inf) points, first at index {int(np.argmax(bad))}"
        )
    if x.shape[0] < 4:
        raise PointCloudError(f"{name} has N = {x.shape[0]} points; at least 4 are needed")
    x = x.astype(np.float32)
    c = x - x.mean(axis=0)
    lam = np.linalg.eigvalsh(c.T.astype(np.float64) @ c)
    if lam[2] <= 0:
        raise PointCloudError(f"{name}: all {x.shape[0]} points coincide")
    if lam[1] <= _COLLINEAR * lam[2]:
        raise PointCloudError(
            f"{name}: all {x.shape[0]} points are collinear (λ1/λ2 = {lam[1] / lam[2]:.1e}); no surface"
        )
    return x


def _count_target(n: int, target: int | None, ratio: float | None) -> int | None:
    if target is not None:
        if isinstance(target, bool) or not isinstance(target, (int, np.integer)):
            raise TypeError(f"target must be an int, got {type(target).__name__}")
        if not 1 <= target <= n:
            raise ValueError(f"target must be in [1, N={n}], got {target}")
        return int(target)
    if ratio is not None:
        if not 0.0 < ratio <= 1.0:
            raise ValueError(f"ratio must be in (0, 1], got {ratio}")
        return max(1, round(ratio * n))
    return None


def _dso_at(padded: tuple, rows: np.ndarray) -> tuple[np.ndarray, ...]:
    """DSO strength, k1, k2 (float32) at `rows`, in blocks of a fixed size."""

    def block(at):
        so = shape_operator(*padded, at=at)
        return so.strength, so.k1, so.k2

    return tuple(a.astype(np.float32) for a in map_rows(block, rows))


def simplify(
    points: ArrayLike,
    *,
    method: str = "octree",
    flatness: float | None = None,
    target: int | None = None,
    ratio: float | None = None,
    max_cost: float | None = None,
    k: int = 16,
    max_depth: int = 12,
    min_depth: int | None = None,
    near_surface: bool = True,
    dummies: bool = True,
    base_share: float = 0.9,
    uniformity: float = 0.2,
    feature_weight: float = 1.0,
    isolation: float | None = 10.0,
    progress: Callable[[str], None] | None = None,
) -> Simplified:
    """Simplify an unorganised point cloud; the kept points are input points.

    Args:
        points: [N, 3] positions, N ≥ 4, finite, not collinear (checked here, so any
            array-like is accepted and a bad one is named in the error).
        method: "octree" (coplanarity octree, thesis §4.1) or "dso" (DSO-aware pair
            contraction, §4.2).
        flatness: octree only: the flatness f ∈ [0, 1/3], e.g. 0.005 (default when no target).
        target: points to keep, 1 ≤ target ≤ N, e.g. N // 10. For "octree" the flatness is
            searched so that the count is as close as the octree allows.
        ratio: target as a fraction of N, in (0, 1], e.g. 0.1.
        max_cost: dso only: stop when no pair costs ≤ max_cost (fraction of the squared
            bounding-box diagonal, e.g. 1e-6); alone it gives the "unique simplified model".
        k: neighbourhood size for normals and DSO, 3 ≤ k < N, e.g. 16.
        max_depth, near_surface, dummies: octree options (see `octree_simplify`).
        min_depth: octree: first level at which a cell may stop, e.g. 2 (the default with a
            flatness); with a target it defaults to the coverage floor of `base_share`.
        base_share: octree with a target count only: no cell stops above the deepest level
            that has at most base_share·target occupied cells, in [0, 1], e.g. 0.9; 0 is the
            plain thesis octree (flat regions end in few, large cells: worse coverage).
        uniformity, feature_weight: dso options (see `contract`).
        isolation: drop outliers first: points whose k-th neighbour is farther than
            isolation × the median k-th-neighbour distance (`isolated_points`), > 1, e.g. 10.0;
            None keeps every point.
        progress: called with a short stage description as the work proceeds.

    Give at most one of flatness / target / ratio (and max_cost only with "dso").
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    given = [
        name
        for name, v in (("flatness", flatness), ("target", target), ("ratio", ratio))
        if v is not None
    ]
    if len(given) > 1:
        raise ValueError(f"give at most one of flatness, target, ratio; got {', '.join(given)}")
    if method == "dso" and flatness is not None:
        raise ValueError(
            "flatness applies to method='octree'; use target, ratio or max_cost with 'dso'"
        )
    if method == "octree" and max_cost is not None:
        raise ValueError("max_cost applies to method='dso'")
    x = check_points(points)
    n = x.shape[0]
    if not 3 <= k < n:
        raise ValueError(f"k must be in [3, N-1={n - 1}], got {k}")
    count = _count_target(n, target, ratio)
    if isolation is not None and not isolation > 1:
        raise ValueError(f"isolation must be > 1 or None, got {isolation}")
    if not 0.0 <= base_share <= 1.0:
        raise ValueError(f"base_share must be in [0, 1], got {base_share}")
    if method == "dso" and count is None and max_cost is None:
        raise ValueError("method='dso' needs target, ratio or max_cost")
    note = progress or (lambda _stage: None)

    # Points near in space near in memory: every later stage gathers neighbours (kNN 2.9×
    # and normals 1.8× faster on 2 million random-order samples).
    order = spatial_order(x)
    x_in, x = x, x[order]
    note(f"normals of {n} points (k={k})")
    all_normals, _, nb = estimate_normals(x, k=k)
    # A stray point would be kept (its own octree cell, or no pair to contract) and set the
    # Hausdorff error: both methods run on the rest.
    kept = np.arange(n)
    if isolation is not None:
        kept = np.flatnonzero(~isolated_points(x, nb, factor=isolation))
    normals = all_normals
    if kept.size < n:
        if kept.size <= k:
            raise PointCloudError(
                f"only {kept.size} of {n} points are not isolated (isolation={isolation}), not more than k={k}; "
                "pass isolation=None to keep them all"
            )
        x, normals, nb = x[kept], all_normals[kept], _without(nb, kept, x)
        n = kept.size
        if count is not None:
            count = min(count, n)
    size = bucket(n)
    padded = (pad_rows(x, size), pad_rows(normals, size), pad_rows(nb, size))

    cells, dummy, used_f, used_depth, used_cost = None, None, None, None, None
    if method == "octree":
        options = dict(
            max_depth=max_depth, min_depth=min_depth, near_surface=near_surface, dummies=dummies
        )
        if count is None:
            used_f = 0.005 if flatness is None else float(flatness)
            used_depth = options["min_depth"] = 2 if min_depth is None else min_depth
            note(f"octree, flatness {used_f:g}")
            res = octree_simplify(x, normals, flatness=used_f, **options)
        else:
            note(f"octree, searching the flatness for {count} points")
            used_f, used_depth, res = octree_for_target(
                x, normals, target=count, base_share=base_share, **options
            )
            if not 0.5 * count <= res.indices.size <= 2 * count:
                raise PointCloudError(
                    f"the octree keeps {res.indices.size} points at best for target {count} on this "
                    f"input (flat cells stop at depth 2 for any flatness); use method='dso'"
                )
        indices, dummy, cells = res.indices, res.dummy, res.cells
        # The octree needs no DSO: compute it at the kept points only.
        strength, k1, k2 = _dso_at(padded, indices)
    else:
        note(f"DSO of {n} points")
        strength, k1, k2 = _dso_at(padded, np.arange(n))
        note(
            f"pair contraction to {count if count is not None else 'cost ' + format(max_cost, 'g')}"
        )
        res = contract(
            # The normals' kNN holds the contraction's: no second search.
            x,
            normals,
            strength,
            target=count,
            max_cost=max_cost,
            k=min(8, k),
            neighbours=nb,
            uniformity=uniformity,
            feature_weight=feature_weight,
            progress=lambda alive: note(f"pair contraction: {alive} points left"),
        )
        indices, used_cost = res.indices, res.max_cost
        dummy = np.zeros(indices.size, bool)
        strength, k1, k2 = strength[indices], k1[indices], k2[indices]
    # Back to the caller's numbering: sorted space → not isolated → input.
    to_input = order[kept]
    indices = to_input[indices]
    if cells is not None:
        cells = dataclasses.replace(
            cells, relevant=to_input[cells.relevant].astype(cells.relevant.dtype)
        )
    if method == "dso":
        ascending = np.argsort(indices)
        indices, strength, k1, k2 = (
            indices[ascending],
            strength[ascending],
            k1[ascending],
            k2[ascending],
        )
    input_normals = np.empty_like(all_normals)
    input_normals[order] = all_normals
    return Simplified(
        indices=indices,
        points=x_in[indices],
        normals=input_normals[indices],
        dso=strength,
        k1=k1,
        k2=k2,
        dummy=dummy,
        cells=cells,
        input_normals=input_normals,
        isolated=np.sort(np.delete(order, kept)),
        method=method,
        flatness=used_f,
        min_depth=used_depth,
        max_cost=used_cost,
        input_count=x_in.shape[0],
    )


def _without(neighbours: np.ndarray, kept: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The kNN lists of the `kept` points renumbered into them; searched again only where a
    kept point lists a dropped one (possible only within 2× of the isolation distance)."""
    renumber = np.full(neighbours.shape[0], -1, np.int64)
    renumber[kept] = np.arange(kept.size)
    nb = renumber[neighbours[kept]]
    if (nb < 0).any():
        nb, _ = knn(x[kept], k=neighbours.shape[1], distances=False)
    return nb.astype(neighbours.dtype)
