"""Differentiable area-uniform sampling of a triangle mesh's surface from fixed random numbers.

Sample s uses three uniforms (u0, u1, u2) ∈ [0, 1): u0 picks the triangle by inverting the
cumulative area distribution (area-weighted, as PyTorch3D's multinomial draw; the choice is a
constant under differentiation), and (u1, u2) give the barycentric weights by the square-root
warp w0 = 1 − √u1, w1 = √u1 (1 − u2), w2 = √u1 u2, uniform over the triangle. The point
w0 a + w1 b + w2 c is linear in the vertices, so gradients flow to them; with the same
uniforms every call samples the same surface locations (common random numbers).

Based on: Turk 1990 ("Generating Random Points in Triangles", Graphics Gems I) and Osada,
Funkhouser, Chazelle & Dobkin 2002 ("Shape distributions", eq. 1); PyTorch3D
`sample_points_from_meshes` (Ravi et al. 2020).
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax import lax
from jaxtyping import Array, Float

from .._types import ArrayLike, Faces
from ._safe import float_dtype, safe_norm


@partial(jax.jit, static_argnames=("return_normals",))
def sample_mesh_points(
    vertices: Float[ArrayLike, "V 3"],
    faces: Faces,
    *,
    uniforms: Float[ArrayLike, "S 3"],
    return_normals: bool = False,
) -> Float[Array, "S 3"] | tuple[Float[Array, "S 3"], Float[Array, "S 3"]]:
    """Points [S, 3] sampled uniformly by area on the mesh (jit, vmap, grad in `vertices`).

    Args:
        vertices: [V, 3]. faces: [T, 3] vertex indices (with nonzero total area).
        uniforms: [S, 3] numbers in [0, 1), e.g. `jax.random.uniform(key, (S, 3))`; column 0
            picks the triangle, columns 1–2 the place in it.
        return_normals: also return the unit normals [S, 3] of the sampled triangles
            (right-handed in the face order; zero on degenerate triangles).
    """
    dtype = float_dtype(vertices)
    v = jnp.asarray(vertices, dtype)
    u = jnp.asarray(uniforms, dtype)
    tri = v[jnp.asarray(faces)]
    cross = jnp.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    cdf = jnp.cumsum(lax.stop_gradient(safe_norm(cross)))
    chosen = jnp.searchsorted(cdf, u[:, 0] * cdf[-1], side="right")
    chosen = jnp.clip(chosen, 0, tri.shape[0] - 1)
    r = jnp.sqrt(u[:, 1])  # u ≥ 0 is data, not a parameter: no gradient flows through it
    w = jnp.stack([1.0 - r, r * (1.0 - u[:, 2]), r * u[:, 2]], axis=1)
    points = jnp.einsum("sk,skd->sd", w, tri[chosen])
    if not return_normals:
        return points
    n = cross[chosen]
    length = safe_norm(n)
    return points, n / jnp.where(length > 0, length, 1.0)[:, None]
