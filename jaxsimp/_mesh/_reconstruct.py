"""Interpolating surface reconstruction by local tangent-plane Delaunay: the input points
become the mesh vertices.

1. Each point p takes its k nearest neighbours, drops those on another sheet (normal more than
   `max_normal_angle` away, or far off p's tangent plane) and projects the rest onto the plane.
2. In that plane, triangle (p, q_j, q_l) is locally Delaunay when its circumcircle holds no other
   neighbour and its circumradius is at most `max_radius` times the neighbourhood radius (an
   empty circle that reaches beyond the neighbourhood proves nothing; a huge one bridges a
   hole). One jitted kernel tests all k² pairs against all k points, for every point at once.
3. p's umbrella is the fan of its Delaunay neighbours in angular order; consecutive neighbours
   whose triangle failed the test leave a gap (a boundary). Each fan triangle is written
   counter-clockwise about p's normal, so orientation comes from the normals.
4. Every vertex votes for its fan triangles. Triangles are accepted greedily by votes, then by
   circumradius (so a one-vote triangle only gets edges no better one wanted), under the rule
   that no directed edge and no vertex triple is used twice — which makes the result an
   oriented manifold (see _mesh_topology).
5. Boundary loops of at most `max_hole_edges` edges are closed by ear cutting; at a vertex
   where several fans meet only the largest stays, and the holes that leaves are closed the
   same way; last, scraps (components of fewer than `min_component_faces` faces) are dropped.

Based on: thesis §3.4 and §4.1.7 (reconstruction of the simplified cloud).
Based on: Gopi, Krishnan & Silva 2000, "Surface Reconstruction based on Lower Dimensional
Localized Delaunay Triangulation", Eurographics.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Bool, Float, Int

from .._errors import ReconstructionError
from .._keys import row_keys, unique_keys
from .._points._dso import tangent_basis
from .._points._neighbours import knn
from .._types import ArrayLike, Points
from ._topology import Mesh, drop_small_components, fill_small_holes, minor_fan_faces

# Its own dimension name, so that a length mismatch reaches the message naming both shapes.
Normals = Float[ArrayLike, "M 3"]

_CHUNK = 2048  # points per kernel call: one compiled shape for every cloud size


@jax.jit
def _fans(
    local: Float[jax.Array, "B K 3"], valid: Bool[jax.Array, "B K"], max_r2: Float[jax.Array, " B"]
) -> tuple[Int[jax.Array, "B K 2"], Bool[jax.Array, "B K"], Float[jax.Array, "B K"]]:
    """Per point: its fan as neighbour-slot pairs, which pairs form a triangle, and their r²."""
    return jax.vmap(_fan_of_point)(local, valid, max_r2)


def _fan_of_point(q, valid, max_r2):
    """q: neighbours in the point's frame (tangent e1, e2, normal), the point at the origin."""
    k = q.shape[0]
    # Triangles (0, a, b) and (0, b, a) share their circle: test each unordered pair once.
    jj, ll = np.triu_indices(k, 1)
    a, b = q[jj], q[ll]
    axb = jnp.cross(a, b)
    axb2 = jnp.sum(axb * axb, axis=-1)
    sq = jnp.sum(q * q, axis=-1)
    # Circumcentre of (0, a, b) in the triangle's own plane:
    # (|a|² b − |b|² a) × (a × b) / 2|a × b|².
    safe = jnp.where(axb2 > 0, axb2, 1.0)
    c = jnp.cross(sq[jj, None] * b - sq[ll, None] * a, axb) / (2 * safe[:, None])
    r2_pair = jnp.sum(c * c, axis=-1)
    # In-circle test in the triangle's plane (a cylinder in 3D): the same answer whichever of
    # the three vertices asks, which is what lets their votes agree on near-cocircular quads.
    unit = axb / jnp.sqrt(safe)[:, None]
    # |q_m − c|² − (q_m · n)², expanded so no [pairs, k, 3] array is formed.
    d2 = sq[None, :] - 2.0 * (c @ q.T) + r2_pair[:, None] - (unit @ q.T) ** 2
    slot = jnp.arange(k)
    other = (slot[None, :] != jj[:, None]) & (slot[None, :] != ll[:, None])
    inside = other & valid[None, :] & (d2 < r2_pair[:, None] * (1.0 - 1e-5))
    empty_pair = ~jnp.any(inside, axis=-1) & (r2_pair <= max_r2)
    empty = jnp.zeros((k, k), bool).at[jj, ll].set(empty_pair).at[ll, jj].set(empty_pair)
    r2 = jnp.zeros((k, k), q.dtype).at[jj, ll].set(r2_pair).at[ll, jj].set(r2_pair)
    cross_n = q[:, None, 0] * q[None, :, 1] - q[:, None, 1] * q[None, :, 0]
    norm = jnp.sqrt(sq[:, None] * sq[None, :])
    tri_ok = (cross_n > 1e-6 * norm) & valid[:, None] & valid[None, :] & empty
    is_neighbour = jnp.any(tri_ok, axis=1) | jnp.any(tri_ok, axis=0)
    angle = jnp.arctan2(q[:, 1], q[:, 0])
    order = jnp.argsort(jnp.where(is_neighbour, angle, 10.0))
    count = jnp.sum(is_neighbour)
    nxt = order[jnp.where(slot + 1 < count, slot + 1, 0)]
    ok = (slot < count) & tri_ok[order, nxt]
    return jnp.stack([order, nxt], axis=-1), ok, r2[order, nxt]


def _local_coordinates(points, normals, neighbours, *, max_normal_angle, max_plane_slope):
    p = points[:, None, :]
    q = points[neighbours]
    d = q - p
    frames = tangent_basis(normals / np.linalg.norm(normals, axis=1, keepdims=True), xp=np)
    uv = np.einsum("nkc,nsc->nks", d, frames)
    height = np.einsum("nkc,nc->nk", d, normals)
    planar = np.linalg.norm(uv, axis=-1)
    local = np.concatenate([uv, height[..., None]], axis=-1)
    cos_normals = np.einsum("nkc,nc->nk", normals[neighbours], normals)
    valid = (
        (planar > 0)
        & (cos_normals >= np.cos(np.radians(max_normal_angle)))
        & (np.abs(height) <= max_plane_slope * planar)
    )
    return local, valid, planar


def _candidate_triangles(points, normals, *, k, max_radius, max_normal_angle, max_plane_slope):
    """Fan triangles of every point: [M, 3] vertex indices (ccw about the owner) and r²/R²."""
    n = len(points)
    neighbours, _ = knn(points, k=min(k, n - 1), distances=False)
    local, valid, planar = _local_coordinates(
        points,
        normals,
        neighbours,
        max_normal_angle=max_normal_angle,
        max_plane_slope=max_plane_slope,
    )
    radius = np.max(np.where(valid, planar, 0.0), axis=1)
    max_r2 = (max_radius * radius) ** 2
    # Scale each neighbourhood to unit radius so the kernel's float32 tolerances are relative.
    scale = np.where(radius > 0, radius, 1.0)
    local = local / scale[:, None, None]
    max_r2 = max_r2 / scale**2
    pairs, ok, r2 = _run_chunked(local.astype(np.float32), valid, max_r2.astype(np.float32))
    owner, slot = np.nonzero(ok)
    j = neighbours[owner, pairs[owner, slot, 0]]
    m = neighbours[owner, pairs[owner, slot, 1]]
    return np.stack([owner, j, m], axis=1), r2[owner, slot]


def _run_chunked(local, valid, max_r2):
    n = len(local)
    pad = (-n) % _CHUNK
    local = np.pad(local, ((0, pad), (0, 0), (0, 0)))
    valid = np.pad(valid, ((0, pad), (0, 0)))
    max_r2 = np.pad(max_r2, (0, pad))
    outs = [
        _fans(local[s : s + _CHUNK], valid[s : s + _CHUNK], max_r2[s : s + _CHUNK])
        for s in range(0, n + pad, _CHUNK)
    ]
    pairs, ok, r2 = (np.concatenate([np.asarray(o[i]) for o in outs])[:n] for i in range(3))
    return pairs, ok, r2


def _canonical(tris: np.ndarray) -> np.ndarray:
    """Rotate each oriented triangle so its smallest index comes first (orientation kept)."""
    shift = np.argmin(tris, axis=1)
    idx = (shift[:, None] + np.arange(3)[None, :]) % 3
    return np.take_along_axis(tris, idx, axis=1)


def _unique_rows(rows: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """np.unique(rows, axis=0, return_inverse=True, return_counts=True), by 1-D keys."""
    key = row_keys(rows, n)
    if key is None:
        return np.unique(rows, axis=0, return_inverse=True, return_counts=True)
    values, inverse, counts = unique_keys(key, return_inverse=True, return_counts=True)
    return np.stack([values // (n * n), values // n % n, values % n], axis=1), inverse, counts


def _greedy_select(tris: np.ndarray, n_vertices: int) -> np.ndarray:
    """Accept triangles in the given priority order unless one of their directed edges or
    their vertex set is already taken; parallel rounds, same result as the sequential greedy."""
    m = len(tris)
    directed = np.stack([tris, np.roll(tris, -1, axis=1)], -1).reshape(-1, 2).astype(np.int64)
    edge_keys = (directed[:, 0] * n_vertices + directed[:, 1]).reshape(m, 3)
    _, edge_res = unique_keys(edge_keys.ravel(), return_inverse=True)
    _, triple_res, _ = _unique_rows(np.sort(tris, axis=1), n_vertices)
    res = np.concatenate([edge_res.reshape(m, 3), edge_res.max() + 1 + triple_res[:, None]], axis=1)
    n_res = int(res.max()) + 1
    alive = np.ones(m, dtype=bool)
    accepted = np.zeros(m, dtype=bool)
    while alive.any():
        idx = np.flatnonzero(alive)
        best = np.full(n_res, m, dtype=np.int64)
        np.minimum.at(best, res[idx].ravel(), np.repeat(idx, 4))
        win = idx[np.all(best[res[idx]] == idx[:, None], axis=1)]
        accepted[win] = True
        taken = np.zeros(n_res, dtype=bool)
        taken[res[win].ravel()] = True
        alive[idx] = ~np.any(taken[res[idx]], axis=1)
    return accepted


def _split_pinches(p, faces, *, max_edges, max_width):
    """Where a vertex carries several fans (two sheets touching at a point), keep its largest
    fan, drop the others' faces and close the small holes that leaves."""
    for _ in range(_PINCH_PASSES):
        minor = minor_fan_faces(faces, len(p))
        if len(minor) == 0:
            break
        faces = np.delete(faces, minor, axis=0)
        if max_edges >= 3:
            faces = fill_small_holes(p, faces, max_edges=max_edges, max_width=max_width)
    return faces


_PINCH_PASSES = 4


def reconstruct(
    points: Points,
    normals: Normals,
    *,
    k: int = 16,
    max_radius: float = 0.6,
    max_normal_angle: float = 90.0,
    max_plane_slope: float = 1.0,
    min_votes: int = 1,
    max_hole_edges: int = 64,
    max_hole_width: float = 2.0,
    min_component_faces: int = 2,
) -> Mesh:
    """Triangulate oriented points; the points become the vertices, in the same order.

    points: float [N, 3]; normals: float [N, 3], consistently oriented (outward), any length.
    k: neighbours per point, 8 ≤ k ≤ 64, e.g. 16. max_radius: largest circumradius as a
    fraction of the neighbourhood radius, (0, 1], e.g. 0.6. max_normal_angle: degrees between
    normals of points on one sheet, e.g. 90. max_plane_slope: |height| / tangent distance of a
    neighbour on one sheet, e.g. 1.0 (45°). min_votes: vertices of a triangle that must list
    it, 1–3, e.g. 1: triangles listed by more vertices are accepted first, so a one-vote
    triangle only takes edges no better one wanted (a lower RMS error than 2 on the bunny and
    Armadillo, whose holes 2 leaves to ear cutting). max_hole_edges, max_hole_width: boundary
    loops of at most this many edges (e.g. 64; 0 closes none) and at most this width in edge
    lengths (e.g. 2.0) are closed (see fill_small_holes); wider ones are holes of the input.
    min_component_faces: smaller edge-connected pieces are dropped at the end, ≥ 1, e.g. 2
    (the default: lone triangles only; larger thresholds drop fingertips too).
    Returns a Mesh whose faces are counter-clockwise about the normals, with every directed
    edge used at most once.
    """
    if not 8 <= k <= 64:
        raise ValueError(f"k must be in [8, 64], got {k}")
    if not 0.0 < max_radius <= 1.0:
        raise ValueError(f"max_radius must be in (0, 1], got {max_radius}")
    if min_component_faces < 1:
        raise ValueError(f"min_component_faces must be >= 1, got {min_component_faces}")
    if min_votes not in (1, 2, 3):
        raise ValueError(f"min_votes must be 1, 2 or 3, got {min_votes}")
    if max_hole_edges < 0:
        raise ValueError(f"max_hole_edges must be >= 0, got {max_hole_edges}")
    p = np.asarray(points, dtype=np.float64)
    nrm = np.asarray(normals, dtype=np.float64)
    if p.shape != nrm.shape:
        raise ValueError(f"normals shape {nrm.shape} differs from points shape {p.shape}")
    if len(p) < 4:
        raise ReconstructionError(f"need at least 4 points, got {len(p)}")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(nrm))):
        raise ReconstructionError("points or normals contain NaN or infinity")
    length = np.linalg.norm(nrm, axis=1, keepdims=True)
    if np.any(length == 0):
        raise ReconstructionError(f"{int(np.sum(length == 0))} normals have zero length")
    nrm = nrm / length
    tris, r2 = _candidate_triangles(
        p,
        nrm,
        k=k,
        max_radius=max_radius,
        max_normal_angle=max_normal_angle,
        max_plane_slope=max_plane_slope,
    )
    if len(tris) == 0:
        raise ReconstructionError("no locally Delaunay triangle found; are the normals right?")
    canon = _canonical(tris)
    unique, inverse, votes = _unique_rows(canon, len(p))
    worst_r2 = np.zeros(len(unique))
    np.maximum.at(worst_r2, inverse.ravel(), r2)
    keep = votes >= min_votes
    unique, votes, worst_r2 = unique[keep], votes[keep], worst_r2[keep]
    order = np.lexsort((worst_r2, -votes))
    faces = unique[order][_greedy_select(unique[order], len(p))]
    if max_hole_edges >= 3:
        faces = fill_small_holes(p, faces, max_edges=max_hole_edges, max_width=max_hole_width)
    faces = _split_pinches(p, faces, max_edges=max_hole_edges, max_width=max_hole_width)
    # Filling closes a scrap inside a hole into a pillow while the hole's own fill covers it.
    faces = drop_small_components(faces, len(p), min_faces=min_component_faces)
    return Mesh(vertices=np.asarray(points, dtype=np.float32), faces=faces.astype(np.int32))
