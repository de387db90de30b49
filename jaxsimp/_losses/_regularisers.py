"""Mesh regularisers with PyTorch3D's definitions: Laplacian smoothing, edge length, normal
consistency.

For one mesh (vmap for batches of equal sizes):
- `mesh_edge_loss`: mean over the unique edges of (‖v_i − v_j‖ − target)².
- `mesh_laplacian_smoothing`: mean over vertices of ‖δ_i‖, δ = L v, with L the uniform
  Laplacian (δ_i = mean of the neighbours − v_i; −v_i for an isolated vertex), or the
  cotangent one: "cot", δ_i = Σ_j w_ij v_j / Σ_j w_ij − v_i with w_ij = cot α_ij +
  cot β_ij (Heron areas clamped to ≥ 1e-12), or "cotcurv", δ_i = (Σ_j w_ij (v_j −
  v_i)) / (4 A_i), A_i the summed area of i's triangles. As in PyTorch3D the weights are
  held constant under differentiation (computed without gradient).
- `mesh_normal_consistency`: for each edge shared by two triangles with opposite vertices
  o_0, o_1 and edge (v0, v1) (v0 < v1), n0 = (v1 − v0) × (o_0 − v0) and
  n1 = −(v1 − v0) × (o_1 − v0); the loss is the mean over such pairs of 1 − cos(n0, n1)
  (cos = n0·n1 / max(‖n0‖‖n1‖, 1e-8)); 0 on a flat sheet, whatever the winding.

Edges are found inside jit from the faces: the 3T half-edges' (min, max) vertex pairs are
sorted (`jnp.lexsort`) and the first of each run marks a unique edge, so shapes stay static.
An edge of n > 2 triangles contributes its n − 1 consecutive pairs to the normal consistency
(PyTorch3D takes all n(n − 1)/2 pairs); on manifold meshes the two agree.

Based on: Nealen, Igarashi, Sorkine & Alexa 2006 ("Laplacian Mesh Optimization"); Desbrun,
Meyer, Schröder & Barr 1999 (cotangent weights); PyTorch3D `mesh_laplacian_smoothing`,
`mesh_edge_loss`, `mesh_normal_consistency` (Ravi et al. 2020).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float

from .._types import ArrayLike, Faces
from ._safe import float_dtype, safe_divide, safe_norm, safe_sqrt

_LAPLACIANS = ("uniform", "cot", "cotcurv")


def _half_edges(faces: Array) -> tuple[Array, Array, Array]:
    """Sorted half-edges: (lo, hi) vertex pairs [3T, 2], their opposite vertices [3T] and a
    first-of-run mask [3T] (True once per unique edge)."""
    f = faces
    ends = jnp.concatenate([f[:, [1, 2]], f[:, [2, 0]], f[:, [0, 1]]])
    opposite = jnp.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    lo, hi = jnp.minimum(ends[:, 0], ends[:, 1]), jnp.maximum(ends[:, 0], ends[:, 1])
    order = jnp.lexsort((hi, lo))
    lo, hi, opposite = lo[order], hi[order], opposite[order]
    first = jnp.concatenate([jnp.ones(1, bool), (lo[1:] != lo[:-1]) | (hi[1:] != hi[:-1])])
    return jnp.stack([lo, hi], 1), opposite, first


def _prepare(vertices, faces):
    dtype = float_dtype(vertices)
    return jnp.asarray(vertices, dtype), jnp.asarray(faces)


@jax.jit
def mesh_edge_loss(
    vertices: Float[ArrayLike, "V 3"],
    faces: Faces,
    *,
    target_length: float | Float[ArrayLike, ""] = 0.0,
) -> Float[Array, ""]:
    """Mean over unique edges of (length − target_length)² (PyTorch3D; jit, vmap, grad)."""
    v, f = _prepare(vertices, faces)
    edges, _, first = _half_edges(f)
    d = v[edges[:, 0]] - v[edges[:, 1]]
    sq = jnp.sum(d * d, -1)
    # (‖d‖ − t)² = ‖d‖² − 2t‖d‖ + t²: no square root (and no singular gradient) at t = 0.
    per_edge = sq - 2 * target_length * safe_sqrt(sq) + target_length**2
    w = first.astype(v.dtype)
    return jnp.sum(per_edge * w) / jnp.sum(w)


def _uniform_delta(v: Array, edges: Array, first: Array) -> Array:
    w = first.astype(v.dtype)
    i, j = edges[:, 0], edges[:, 1]
    n = v.shape[0]
    deg = jax.ops.segment_sum(w, i, n) + jax.ops.segment_sum(w, j, n)
    inv = lax.stop_gradient(safe_divide(jnp.ones_like(deg), deg))
    acc = jax.ops.segment_sum(w[:, None] * v[j], i, n) + jax.ops.segment_sum(
        w[:, None] * v[i], j, n
    )
    return inv[:, None] * acc - v


def _cot_weights(v: Array, f: Array) -> tuple[Array, Array]:
    """Per-face cotangents [T, 3] (of each corner's angle) and inverse vertex areas [V]."""
    t = lax.stop_gradient(v[f])
    a = safe_norm(t[:, 1] - t[:, 2])
    b = safe_norm(t[:, 0] - t[:, 2])
    c = safe_norm(t[:, 0] - t[:, 1])
    s = 0.5 * (a + b + c)
    area = jnp.sqrt(jnp.maximum(s * (s - a) * (s - b) * (s - c), 1e-12))
    a2, b2, c2 = a * a, b * b, c * c
    cot = jnp.stack([b2 + c2 - a2, a2 + c2 - b2, a2 + b2 - c2], 1) / area[:, None] / 4.0
    vert_area = jax.ops.segment_sum(jnp.repeat(area, 3), f.reshape(-1), v.shape[0])
    return cot, safe_divide(jnp.ones_like(vert_area), vert_area)


def _cot_delta(v: Array, f: Array, method: str) -> Array:
    cot, inv_area = _cot_weights(v, f)
    # Corner k's cotangent weighs the edge opposite it: (1, 2), (2, 0), (0, 1); both ways.
    ii = jnp.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    jj = jnp.concatenate([f[:, 2], f[:, 0], f[:, 1]])
    w = jnp.concatenate([cot[:, 0], cot[:, 1], cot[:, 2]])
    rows, cols, w = jnp.concatenate([ii, jj]), jnp.concatenate([jj, ii]), jnp.concatenate([w, w])
    n = v.shape[0]
    lv = jax.ops.segment_sum(w[:, None] * v[cols], rows, n)
    row_sum = jax.ops.segment_sum(w, rows, n)
    if method == "cot":
        return lax.stop_gradient(safe_divide(jnp.ones_like(row_sum), row_sum))[:, None] * lv - v
    return (lv - row_sum[:, None] * v) * (0.25 * inv_area)[:, None]


@partial(jax.jit, static_argnames=("method",))
def mesh_laplacian_smoothing(
    vertices: Float[ArrayLike, "V 3"], faces: Faces, *, method: str = "uniform"
) -> Float[Array, ""]:
    """Mean over vertices of ‖L v‖ (PyTorch3D; jit, vmap, grad).

    method: "uniform" (default; neighbours' mean − v), "cot" (cotangent-weighted mean − v)
    or "cotcurv" (cotangent Laplacian / 4·area, the mean-curvature normal); weights are
    constants under differentiation, as in PyTorch3D.
    """
    if method not in _LAPLACIANS:
        raise ValueError(f"method must be one of {_LAPLACIANS}, got {method!r}")
    v, f = _prepare(vertices, faces)
    if method == "uniform":
        edges, _, first = _half_edges(f)
        delta = _uniform_delta(v, edges, first)
    else:
        delta = _cot_delta(v, f, method)
    return jnp.mean(safe_norm(delta))


@jax.jit
def mesh_normal_consistency(vertices: Float[ArrayLike, "V 3"], faces: Faces) -> Float[Array, ""]:
    """Mean over pairs of triangles sharing an edge of 1 − cos of their normals (PyTorch3D;
    jit, vmap, grad); 0 when no edge is shared."""
    v, f = _prepare(vertices, faces)
    edges, opposite, first = _half_edges(f)
    paired = ~first[1:]  # half-edge h + 1 continues h's run: the two share an edge
    v0, v1 = v[edges[1:, 0]], v[edges[1:, 1]]
    e = v1 - v0
    n0 = jnp.cross(e, v[opposite[:-1]] - v0)
    n1 = -jnp.cross(e, v[opposite[1:]] - v0)
    cos = jnp.sum(n0 * n1, -1) / jnp.maximum(safe_norm(n0) * safe_norm(n1), 1e-8)
    w = paired.astype(v.dtype)
    return safe_divide(jnp.sum((1.0 - cos) * w), jnp.sum(w))
