"""Exact point–triangle squared distance and point–mesh distances, differentiable in the
points and the vertices.

The closest point of a triangle to p is found by Ericson's region method (Voronoi regions of
the three vertices, three edges and the face, tested in that order with dot products only),
written branch-free: every region's candidate is formed with guarded denominators and the
first region that holds is selected with `jnp.where`. A degenerate triangle (zero area: a
segment or a point) has no face region; its corners are collinear, and its distance is the
distance to its longest edge. The region logic gives the closest point's barycentric coordinates
(v, w) and runs without gradient: by Danskin's theorem the derivative of the minimum over
the triangle is the derivative of ‖p − (a + v (b − a) + w (c − a))‖² at fixed (v, w), which
is smooth, needs no square root and is finite everywhere (0 for a point on the triangle),
and its backward pass is a few multiply-adds.

Point–mesh distances take the nearest of a set of candidate triangles per point: all of them
(small meshes; found in tiles with no gradient, then recomputed at the chosen triangle), or
static integer candidates from a host index (`mesh_candidates`: the k triangles whose
centroids are nearest, by SciPy's cKDTree; exact whenever the true nearest triangle is among
them). `point_mesh_face_distance` is PyTorch3D's: the mean over points of the squared
distance to the nearest triangle plus the mean over triangles of the squared distance to the
nearest point.

Based on: Ericson 2005, "Real-Time Collision Detection", §5.1.5 (ClosestPtPointTriangle);
PyTorch3D `point_mesh_face_distance` (Ravi et al. 2020).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, Int

from .._types import ArrayLike, Faces
from ._safe import float_dtype, safe_divide

_FACE_TILE = 256


def _dot(u: Array, v: Array) -> Array:
    return jnp.sum(u * v, axis=-1)


def _segment_param(p: Array, a: Array, b: Array) -> Array:
    ab = b - a
    return jnp.clip(safe_divide(_dot(p - a, ab), _dot(ab, ab)), 0.0, 1.0)


def closest_barycentric(
    p: Float[Array, "*P 3"],
    a: Float[Array, "*T 3"],
    b: Float[Array, "*T 3"],
    c: Float[Array, "*T 3"],
) -> tuple[Float[Array, "*B"], Float[Array, "*B"]]:
    """(v, w): the point of triangle abc nearest to p is a + v (b − a) + w (c − a)
    (Ericson §5.1.5, branch-free), broadcasting over the leading axes."""
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    e43, e56 = d4 - d3, d5 - d6
    zero, one = jnp.zeros_like(vc), jnp.ones_like(vc)
    t_ab = jnp.clip(safe_divide(d1, d1 - d3), 0.0, 1.0)
    t_ac = jnp.clip(safe_divide(d2, d2 - d6), 0.0, 1.0)
    t_bc = jnp.clip(safe_divide(e43, e43 + e56), 0.0, 1.0)
    total = va + vb + vc  # = ‖ab × ac‖²
    regions = [  # Ericson's order: the first that holds is the answer
        ((d1 <= 0) & (d2 <= 0), zero, zero),  # vertex a
        ((d3 >= 0) & (d4 <= d3), one, zero),  # vertex b
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), t_ab, zero),  # edge ab
        ((d6 >= 0) & (d5 <= d6), zero, one),  # vertex c
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), zero, t_ac),  # edge ac
        ((va <= 0) & (e43 >= 0) & (e56 >= 0), 1.0 - t_bc, t_bc),  # edge bc
    ]
    v, w = safe_divide(vb, total), safe_divide(vc, total)  # the face
    for cond, rv, rw in reversed(regions):
        v, w = jnp.where(cond, rv, v), jnp.where(cond, rw, w)
    # A triangle of (numerically) zero area has no face region. Its corners are collinear,
    # so its three edges are covered by the longest one: the nearest point lies on that.
    scale = _dot(ab, ab) + _dot(ac, ac)
    flat = total <= 64 * jnp.finfo(total.dtype).eps * scale * scale
    bc = c - b
    lab, lac, lbc = _dot(ab, ab), _dot(ac, ac), _dot(bc, bc)
    use_ab = (lab >= lac) & (lab >= lbc)
    use_ac = ~use_ab & (lac >= lbc)
    s_ab, s_ac, s_bc = _segment_param(p, a, b), _segment_param(p, a, c), _segment_param(p, b, c)
    seg_v = jnp.where(use_ab, s_ab, jnp.where(use_ac, zero, 1.0 - s_bc))
    seg_w = jnp.where(use_ab, zero, jnp.where(use_ac, s_ac, s_bc))
    return jnp.where(flat, seg_v, v), jnp.where(flat, seg_w, w)


@jax.jit
def point_triangle_distance(
    points: Float[ArrayLike, "*P 3"], triangles: Float[ArrayLike, "*T 3 3"]
) -> Float[Array, "*B"]:
    """Squared distance of each point to its triangle (exact; jit, vmap, grad in both).

    points: [..., 3]; triangles: [..., 3, 3] (corners a, b, c along the second-last axis),
    broadcast against each other, e.g. points [P, 1, 3] and triangles [1, T, 3, 3] give the
    [P, T] table. Returns squared distances [...] in the inputs' dtype.
    """
    dtype = float_dtype(points, triangles)
    p, tri = jnp.asarray(points, dtype), jnp.asarray(triangles, dtype)
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    # Danskin: the derivative of a minimum over the triangle is the derivative at the
    # minimiser, so the region logic needs no gradient (and has no singular one to guard).
    v, w = lax.stop_gradient(closest_barycentric(p, a, b, c))
    gap = p - (a + v[..., None] * (b - a) + w[..., None] * (c - a))
    return jnp.sum(gap * gap, -1)


def _nearest_in_all(queries: Array, table_fn, tile: int) -> Array:
    """argmin over all items of table_fn(query_tile) [tile, n_items], in tiles of queries
    (no gradient): memory is one tile's table."""
    q = lax.stop_gradient(queries)
    n = q.shape[0]
    size = min(tile, n)
    pad = -n % size
    q = jnp.concatenate([q, jnp.broadcast_to(q[:1], (pad, *q.shape[1:]))]) if pad else q
    tiles = q.reshape(-1, size, *q.shape[1:])
    best = lax.map(lambda t: jnp.argmin(table_fn(t), axis=1).astype(jnp.int32), tiles)
    return best.reshape(-1)[:n]


def _triangles(vertices: Array, faces: Array) -> Array:
    return vertices[faces]  # [T, 3, 3]


@partial(jax.jit, static_argnames=("tile",))
def point_face_distance(
    points: Float[ArrayLike, "P 3"],
    vertices: Float[ArrayLike, "V 3"],
    faces: Faces,
    *,
    candidates: Int[ArrayLike, "P K"] | None = None,
    tile: int = _FACE_TILE,
) -> Float[Array, P]:
    """Squared distance [P] of every point to the nearest triangle (jit, vmap, grad).

    Args:
        points: [P, 3]. vertices: [V, 3]. faces: [T, 3] vertex indices.
        candidates: optional int [P, K] triangle indices to search per point (e.g. the
            first of `mesh_candidates`); None: all T triangles, in tiles of `tile` points
            (P × T work: small meshes).
        tile: points per block of the all-triangles search (static), e.g. 256.
    """
    dtype = float_dtype(points, vertices)
    p, v = jnp.asarray(points, dtype), jnp.asarray(vertices, dtype)
    tri = _triangles(v, jnp.asarray(faces))
    if candidates is None:
        tri0 = lax.stop_gradient(tri)
        best = _nearest_in_all(p, lambda q: point_triangle_distance(q[:, None], tri0[None]), tile)
        return point_triangle_distance(p, tri[best])
    cand = jnp.asarray(candidates)
    d = point_triangle_distance(p[:, None], tri[cand])
    best = jnp.argmin(lax.stop_gradient(d), axis=1)
    return jnp.take_along_axis(d, best[:, None], 1)[:, 0]


@partial(jax.jit, static_argnames=("tile",))
def face_point_distance(
    points: Float[ArrayLike, "P 3"],
    vertices: Float[ArrayLike, "V 3"],
    faces: Faces,
    *,
    candidates: Int[ArrayLike, "T K"] | None = None,
    tile: int = _FACE_TILE,
) -> Float[Array, T]:
    """Squared distance [T] of every triangle to the nearest point (jit, vmap, grad).

    candidates: optional int [T, K] point indices to search per triangle (e.g. the second
    of `mesh_candidates`); None: all P points, in tiles of `tile` triangles.
    """
    dtype = float_dtype(points, vertices)
    p, v = jnp.asarray(points, dtype), jnp.asarray(vertices, dtype)
    tri = _triangles(v, jnp.asarray(faces))
    if candidates is None:
        p0 = lax.stop_gradient(p)
        best = _nearest_in_all(tri, lambda t: point_triangle_distance(p0[None], t[:, None]), tile)
        return point_triangle_distance(p[best], tri)
    cand = jnp.asarray(candidates)
    d = point_triangle_distance(p[cand], tri[:, None])
    best = jnp.argmin(lax.stop_gradient(d), axis=1)
    return jnp.take_along_axis(d, best[:, None], 1)[:, 0]


@partial(jax.jit, static_argnames=("tile",))
def point_mesh_face_distance(
    points: Float[ArrayLike, "P 3"],
    vertices: Float[ArrayLike, "V 3"],
    faces: Faces,
    *,
    point_candidates: Int[ArrayLike, "P K"] | None = None,
    face_candidates: Int[ArrayLike, "T L"] | None = None,
    tile: int = _FACE_TILE,
) -> Float[Array, ""]:
    """PyTorch3D's `point_mesh_face_distance` for one mesh and one cloud (jit, vmap, grad):
    mean over points of the squared distance to the nearest triangle + mean over triangles
    of the squared distance to the nearest point. Candidates as in `point_face_distance`
    and `face_point_distance`; vmap for batches of equal sizes."""
    pf = point_face_distance(points, vertices, faces, candidates=point_candidates, tile=tile)
    fp = face_point_distance(points, vertices, faces, candidates=face_candidates, tile=tile)
    return jnp.mean(pf) + jnp.mean(fp)


def mesh_candidates(
    points: Float[ArrayLike, "P 3"], vertices: Float[ArrayLike, "V 3"], faces: Faces, *, k: int = 8
) -> tuple[Int[np.ndarray, "P k"], Int[np.ndarray, "T k"]]:
    """Host index for the point–mesh distances: (the k triangles whose centroids are nearest
    each point [P, k], the k points nearest each triangle's centroid [T, k]), int32.

    cKDTree queries (host, not traceable). k is clipped to T and to P, e.g. 8. The search
    is exact where the nearest triangle (point) is among the candidates, which holds for
    fine, even meshes; raise k for meshes with long triangles.
    """
    from scipy.spatial import cKDTree

    p = np.asarray(points, np.float64)
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    if k < 1:
        raise ValueError(f"k must be ≥ 1, got {k}")
    centroids = v[f].mean(axis=1)
    kf, kp = min(k, len(f)), min(k, len(p))
    _, pf = cKDTree(centroids).query(p, k=kf, workers=-1)
    _, fp = cKDTree(p).query(centroids, k=kp, workers=-1)
    return (
        np.asarray(pf, np.int32).reshape(len(p), kf),
        np.asarray(fp, np.int32).reshape(len(f), kp),
    )
