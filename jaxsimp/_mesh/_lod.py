"""Simplify, then reconstruct, then derive levels of detail: the thesis' static pipeline
(3.4, 4.1.6–4.1.8) as one call.

1. Simplification of the cloud (`simplify`): by default the octree (relevant points, their
   oriented normals, dummy vertices and the cells); "dso" pair contraction also serves the
   feature order.
2. Interpolating reconstruction of the kept points (`reconstruct`) and merging of the dummy
   vertices (`merge_dummy_vertices`): the base level, lod0.
3. A hierarchy over the base ("uniform": depth-first octree reduction; "feature": one-ring
   coplanar reduction) and one reconstruction per coarser level.
4. Optionally (`fit`), every level's vertices move to their plane-quadric optimum over the
   input points (`fit_vertices`) and its edges flip where that brings the surface closer to
   them (`flip_edges`): the mesh no longer interpolates, and its error drops.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from .._points._simplify import Simplified, simplify
from .._types import Points
from ._dummy_merge import merge_dummy_vertices
from ._flip import flip_edges
from ._hierarchy import ORDERS, Hierarchy, depth_first_hierarchy, level_meshes, one_ring_hierarchy
from ._reconstruct import reconstruct
from ._topology import Mesh
from ._vertex_fit import fit_vertices


@dataclasses.dataclass(frozen=True)
class LodResult:
    """Levels finest first: `meshes[i]` is over input points `indices[i]` (its vertex j is
    input point indices[i][j]; with `fit` it stands for that point, moved). `hierarchy` is None
    when only the base was asked for."""

    simplified: Simplified
    hierarchy: Hierarchy | None
    meshes: list[Mesh]
    indices: list[np.ndarray]


def level_counts(base_count: int, levels: int) -> list[int]:
    """Point counts of `levels` levels (≥ 1, e.g. 4), halving from the base, at least 4."""
    if levels < 1:
        raise ValueError(f"levels must be >= 1, got {levels}")
    return [max(4, base_count >> i) for i in range(levels)]


def reconstruct_lod(
    points: Points,
    *,
    flatness: float | None = None,
    target: int | None = None,
    ratio: float | None = None,
    counts: list[int] | None = None,
    levels: int | None = None,
    order: str = "uniform",
    method: str = "octree",
    k: int = 16,
    fit: bool = False,
    progress: Callable[[str], None] | None = None,
) -> LodResult:
    """Simplify `points` [N, 3] by the octree (flatness / target / ratio as in `simplify`),
    reconstruct the base and, when `counts` (point counts of the coarser levels, e.g.
    [2000, 500]) or `levels` (total levels, halving, e.g. 4) is given, the coarser levels in
    `order` "uniform" or "feature". method: "octree" or "dso" for the base (the uniform order
    needs the octree; dso takes target or ratio). k: neighbours for normals and
    reconstruction, e.g. 16. fit: move each level's vertices by `fit_vertices`, then flip its
    edges by `flip_edges` (lower error, vertices no longer input points)."""
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
    if method == "dso" and order == "uniform" and (counts is not None or levels is not None):
        raise ValueError(
            "order='uniform' reduces the octree: use method='octree' or order='feature'"
        )
    if counts is not None and levels is not None:
        raise ValueError("give at most one of counts and levels")
    if counts is not None and any(c < 4 for c in counts):
        raise ValueError(f"counts must all be >= 4, got {counts}")
    note = progress or (lambda _stage: None)
    simplified = simplify(
        points, method=method, flatness=flatness, target=target, ratio=ratio, k=k, progress=note
    )
    note(f"reconstructing {simplified.indices.size} points")
    raw = reconstruct(simplified.points, simplified.normals)
    base, kept = merge_dummy_vertices(raw, simplified.dummy)
    base_index = simplified.indices[kept]
    if counts is None and levels is None:
        return LodResult(
            simplified, None, [_fit(base, points, simplified)] if fit else [base], [base_index]
        )
    wanted = level_counts(len(base_index), levels)[1:] if levels is not None else list(counts)
    note(f"{order} hierarchy over {len(base_index)} points")
    if order == "uniform":
        hierarchy = depth_first_hierarchy(points, simplified.cells, base, base_index)
    else:
        hierarchy = one_ring_hierarchy(base, base_index)
    # Coarser levels of the uniform order hold octree points that are not in the base: they take
    # the normals simplify estimated for every input point.
    normals = simplified.input_normals
    note(f"reconstructing levels of {wanted} points")
    coarse = level_meshes(points, normals, hierarchy, [hierarchy.step(count=c) for c in wanted])
    meshes = [base] + [m for _, m in coarse]
    if fit:
        note(f"fitting the vertices of {len(meshes)} levels")
        meshes = [_fit(m, points, simplified) for m in meshes]
    return LodResult(simplified, hierarchy, meshes, [base_index] + [i for i, _ in coarse])


def _fit(mesh: Mesh, points: Points, simplified: Simplified) -> Mesh:
    v = fit_vertices(mesh.vertices, points, faces=mesh.faces, normals=simplified.input_normals)
    # Flips after the fit: the edges are judged against the vertices as they end up.
    return Mesh(vertices=v, faces=flip_edges(v, mesh.faces, points))
