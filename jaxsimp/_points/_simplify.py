"""Point-cloud simplification: `simplify(points, method="octree" | "dso", ...)` keeps a subset
of the input points, chosen by octree coplanarity or by DSO-aware pair contraction.

Both methods share the front of the pipeline: check the cloud, Morton order, kNN, PCA normals
with MST orientation, drop isolated points; the DSO (curvature and feature strength) of the
kept points comes with the result.

Based on: thesis §4.1 (coplanarity octree), §4.2 (DSO-aware pair contraction), §3.3 (DSO).
Based on: Pauly et al. 2002 (PCA normals) and Hoppe et al. 1992 (their orientation).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from jaxtyping import Bool, Float, Int

from .._errors import OutlierWarning, PointCloudError
from .._padding import bucket, map_rows, pad_rows
from .._types import ArrayLike
from ._contraction import contract
from ._dso import shape_operator
from ._neighbours import far_points, isolated_points, knn
from ._normals import estimate_normals
from ._octree import OctreeCells, octree_for_target, octree_simplify, spatial_order

METHODS = ("octree", "dso")
# Relative second PCA eigenvalue below which a cloud is a line (no surface to simplify).
_COLLINEAR = 1e-10
# Largest spread, relative to the largest coordinate, of points that coincide (4 float32 ulps).
_COINCIDE = 4.0 * float(np.finfo(np.float32).eps)
# Distance from the centre, over the median, beyond which a point warns (`far_points`).
_FAR = 100.0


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
            both back to `simplify` to repeat the result without the search).
        max_cost (dso): the largest pair cost accepted, in the unit of `simplify`'s max_cost
            (a fraction of the squared bounding-box diagonal, e.g. 1e-6; never above the
            max_cost given).
        input_count: N.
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
    """The cloud as float32 [N, 3], or PointCloudError naming what is wrong with it.

    Float32 on purpose, whatever the input dtype: it is the precision of every step of
    `simplify` (octree keys, contraction kernels, the coincidence test below), so float64
    input is rounded here once, and a value beyond float32's range is an error, not an inf.
    """
    x = np.asarray(points)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"{name} must have shape [N, 3], got {x.shape}")
    n = x.shape[0]
    if n == 0:
        raise PointCloudError(f"{name} is empty (0 points)")
    bad = ~np.isfinite(x).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        count = int(bad.sum())
        what = "1 point is" if count == 1 else f"{count} points are"
        raise PointCloudError(
            f"{name}: {what} not finite ({'' if count == 1 else 'first: '}point {i}: "
            f"{_coords(x[i])})"
        )
    if n < 4:
        raise PointCloudError(f"{name} has N = {n} points; at least 4 are needed")
    x32 = x.astype(np.float32)
    if not np.isfinite(x32).all():
        i = int(np.argmax(~np.isfinite(x32).all(axis=1)))
        raise PointCloudError(f"{name}: point {i} ({_coords(x[i])}) is beyond float32's range")
    x = x32
    # Coincident to float32 precision: a spread of a few ulps of the coordinates (the
    # eigenvalues of such a cloud are rounding noise, of either sign).
    spread, scale = float(np.ptp(x, axis=0).max()), float(np.abs(x).max())
    if spread <= _COINCIDE * scale:
        raise PointCloudError(
            f"{name}: all {n} points coincide (spread {spread:.3g} at coordinates up to "
            f"{scale:.3g})"
        )
    c = x.astype(np.float64)
    c -= c.mean(axis=0)
    lam = np.linalg.eigvalsh(c.T @ c)
    if lam[1] <= _COLLINEAR * lam[2]:
        raise PointCloudError(
            f"{name}: all {n} points are collinear "
            f"(λ1/λ2 = {max(lam[1], 0.0) / lam[2]:.1e}); no surface"
        )
    return x


def _coords(p: np.ndarray) -> str:
    return " ".join(f"{float(v):g}" for v in p)


def _warn_far(x: np.ndarray, dropped: np.ndarray) -> None:
    """OutlierWarning for points over _FAR × the median distance from the centre
    (`far_points`), which set the bounding box of every bounding-box-relative option."""
    far = far_points(x, factor=_FAR)
    if not far.index.size:
        return
    i = int(far.index[0, 0])
    fate = (
        "dropped as isolated"
        if dropped[i]
        else "kept: it sets the bounding box that max_cost and the octree are relative to"
    )
    more = f" and {len(far.ratio) - 1} more" if len(far.ratio) > 1 else ""
    warnings.warn(
        f"points: point {i} ({_coords(x[i])}) lies {far.ratio[0]:.3g}× the median distance "
        f"from the centre{more} (over {_FAR:g}×); {fate}",
        OutlierWarning,
        stacklevel=3,
    )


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

    points: [N, 3] positions, N ≥ 4, finite, not collinear (checked here, so any array-like is
    accepted and a bad one is named in the error). The work is float32 whatever the input dtype
    (`check_points`): float64 input is rounded once and every float output is float32;
    `points[result.indices]` gives the kept points at the input's precision. method: "octree"
    (coplanarity octree, thesis §4.1) or "dso" (DSO-aware pair contraction, §4.2). flatness:
    octree only: the flatness f ∈ [0, 1/3], e.g. 0.005 (the default when no target). target:
    points to keep, 1 ≤ target ≤ N, e.g. N // 10; for "octree" the flatness is searched so that
    the count is as close as the octree allows. ratio: the target as a fraction of N, in (0, 1],
    e.g. 0.1.
    max_cost: dso only: stop when no pair costs ≤ max_cost, as a fraction of the squared
    bounding-box diagonal (of the points left after the isolation drop), ≥ 0, e.g. 1e-6;
    alone it gives the "unique simplified model". k: neighbourhood size for normals and DSO,
    3 ≤ k < N, e.g. 16. max_depth, near_surface, dummies: octree options (see
    `octree_simplify`). min_depth: octree: first level at which a cell may stop, e.g. 2 (the
    default with a flatness); with a target it defaults to the coverage floor of
    `base_share`. base_share: octree with a target count only: no cell stops above the
    deepest level that has at most base_share·target occupied cells, in [0, 1], e.g. 0.9; 0
    is the plain thesis octree (flat regions end in few, large cells: worse coverage).
    uniformity, feature_weight: dso options (see `contract`). isolation: drop outliers
    first: points whose k-th neighbour is farther than isolation × the median k-th-neighbour
    distance (`isolated_points`), > 1, e.g. 10.0; None keeps every point. progress: called
    with a short stage description as the work proceeds.

    Give at most one of flatness / target / ratio (and max_cost only with "dso").
    """
    _check_options(method, flatness, target, ratio, max_cost)
    x_in = check_points(points)
    count = _check_counts(x_in.shape[0], k, target, ratio, isolation, base_share)
    if method == "dso" and count is None and max_cost is None:
        raise ValueError("method='dso' needs target, ratio or max_cost")
    note = progress or (lambda _stage: None)

    # Points near in space near in memory: every later stage gathers neighbours.
    order = spatial_order(x_in)
    x = x_in[order]
    note(f"normals of {x.shape[0]} points (k={k})")
    # Every point's normal: the octree's near-surface test reads them in every cell it tests.
    all_normals, _, nb = estimate_normals(x, k=k)
    # A stray point would be kept (its own octree cell, or no pair to contract) and set the
    # Hausdorff error: both methods run on the rest.
    kept, x, normals, nb = _drop_isolated(x, all_normals, nb, k=k, isolation=isolation)
    dropped = np.ones(x_in.shape[0], bool)
    dropped[order[kept]] = False
    _warn_far(x_in, dropped)
    if count is not None:
        count = min(count, kept.size)
    padded = _pad(x, normals, nb)
    if method == "octree":
        choice = _choose_by_octree(
            x,
            normals,
            padded,
            count=count,
            flatness=flatness,
            base_share=base_share,
            options=dict(
                max_depth=max_depth, min_depth=min_depth, near_surface=near_surface, dummies=dummies
            ),
            note=note,
        )
    else:
        choice = _choose_by_contraction(
            x,
            normals,
            nb,
            padded,
            count=count,
            max_cost=max_cost,
            k=k,
            uniformity=uniformity,
            feature_weight=feature_weight,
            note=note,
        )
    return _in_input_order(choice, x_in, all_normals, order, kept, method)


class _Choice(NamedTuple):
    """What a method kept, numbered in the sorted, non-isolated cloud, and its settings."""

    indices: np.ndarray
    dummy: np.ndarray
    cells: OctreeCells | None
    strength: np.ndarray
    k1: np.ndarray
    k2: np.ndarray
    flatness: float | None = None
    min_depth: int | None = None
    max_cost: float | None = None


def _check_options(method, flatness, target, ratio, max_cost) -> None:
    """Misuse visible from the arguments alone, before the cloud is read."""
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


def _check_counts(n, k, target, ratio, isolation, base_share) -> int | None:
    """The options that depend on N checked; the target count (None: none asked)."""
    if not 3 <= k < n:
        raise ValueError(f"k must be in [3, N-1={n - 1}], got {k}")
    count = _count_target(n, target, ratio)
    if isolation is not None and not isolation > 1:
        raise ValueError(f"isolation must be > 1 or None, got {isolation}")
    if not 0.0 <= base_share <= 1.0:
        raise ValueError(f"base_share must be in [0, 1], got {base_share}")
    return count


def _drop_isolated(x, normals, nb, *, k, isolation):
    """The points that are not isolated (indices into x), their positions, normals and kNN."""
    n = x.shape[0]
    kept = np.arange(n)
    if isolation is not None:
        kept = np.flatnonzero(~isolated_points(x, nb, factor=isolation))
    if kept.size == n:
        return kept, x, normals, nb
    if kept.size <= k:
        raise PointCloudError(
            f"only {kept.size} of {n} points are not isolated (isolation={isolation}), "
            f"not more than k={k}; "
            "pass isolation=None to keep them all"
        )
    return kept, x[kept], normals[kept], _without(nb, kept, x)


def _pad(x, normals, nb) -> tuple:
    """Rows padded to a size bucket: the DSO kernel compiles once per bucket, not per N."""
    size = bucket(x.shape[0])
    return pad_rows(x, size), pad_rows(normals, size), pad_rows(nb, size)


def _choose_by_octree(x, normals, padded, *, count, flatness, base_share, options, note):
    """Octree coplanarity (thesis §4.1) at a flatness, or at the one searched for `count`."""
    if count is None:
        used_f = 0.005 if flatness is None else float(flatness)
        used_depth = options["min_depth"] = (
            2 if options["min_depth"] is None else options["min_depth"]
        )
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
    # The octree needs no DSO: compute it at the kept points only.
    strength, k1, k2 = _dso_at(padded, res.indices)
    return _Choice(res.indices, res.dummy, res.cells, strength, k1, k2, used_f, used_depth)


def _choose_by_contraction(
    x, normals, nb, padded, *, count, max_cost, k, uniformity, feature_weight, note
):
    """DSO-aware pair contraction (thesis §4.2): the DSO of every point steers the costs."""
    note(f"DSO of {x.shape[0]} points")
    strength, k1, k2 = _dso_at(padded, np.arange(x.shape[0]))
    note(f"pair contraction to {count if count is not None else 'cost ' + format(max_cost, 'g')}")
    res = contract(
        x,
        normals,
        strength,
        target=count,
        max_cost=max_cost,
        k=min(8, k),
        # The normals' kNN holds the contraction's: no second search.
        neighbours=nb,
        uniformity=uniformity,
        feature_weight=feature_weight,
        progress=lambda alive: note(f"pair contraction: {alive} points left"),
    )
    i = res.indices
    dummy = np.zeros(i.size, bool)
    return _Choice(i, dummy, None, strength[i], k1[i], k2[i], max_cost=res.max_cost)


def _in_input_order(choice, x_in, all_normals, order, kept, method) -> Simplified:
    """The result in the caller's numbering: sorted space → not isolated → input."""
    to_input = order[kept]
    indices = to_input[choice.indices]
    strength, k1, k2, cells = choice.strength, choice.k1, choice.k2, choice.cells
    if cells is not None:
        cells = dataclasses.replace(
            cells, relevant=to_input[cells.relevant].astype(cells.relevant.dtype)
        )
    if method == "dso":
        # Contraction keeps no order of its own: ascending input indices, like the octree.
        ascending = np.argsort(indices)
        indices, strength, k1, k2 = (a[ascending] for a in (indices, strength, k1, k2))
    input_normals = np.empty_like(all_normals)
    input_normals[order] = all_normals
    return Simplified(
        indices=indices,
        points=x_in[indices],
        normals=input_normals[indices],
        dso=strength,
        k1=k1,
        k2=k2,
        dummy=choice.dummy,
        cells=cells,
        input_normals=input_normals,
        isolated=np.sort(np.delete(order, kept)),
        method=method,
        flatness=choice.flatness,
        min_depth=choice.min_depth,
        max_cost=choice.max_cost,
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
