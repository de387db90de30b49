"""Per-frame affine track of an animation (thesis §5.4).

For a reference shape R [V, 3] and frames X_t [V, 3], A_t = argmin ‖X_t − [R 1] A_tᵀ‖²: one 4×4
Gram matrix G = [R 1]ᵀ[R 1] shared by every frame, so the whole track is one batched solve.
The normalised frame is Y_t = A_t⁻¹ X_t, which removes global rotation, scale, shear and
translation before the PCA.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._types import Affines, ArrayLike, Frames


@jax.jit
def fit_affine(frames: Frames, reference: Float[ArrayLike, "V 3"]) -> Float[Array, "F 4 4"]:
    """Least-squares affine maps A_t [4, 4] from `reference` [V, 3] to each frame of `frames`
    [F, V, 3] (column vectors, last row 0 0 0 1); jit-compiled, differentiable."""
    frames = jnp.asarray(frames)
    ref = jnp.asarray(reference, frames.dtype)
    # Centre on the reference centroid so the 4×4 system is well conditioned far from the origin.
    c = ref.mean(axis=0)
    rh = jnp.concatenate([ref - c, jnp.ones_like(ref[:, :1])], axis=1)
    gram = rh.T @ rh
    rhs = jnp.einsum("vi,fvj->fij", rh, frames)  # [F, 4, 3]
    sol = jnp.linalg.solve(jnp.broadcast_to(gram, rhs.shape[:1] + gram.shape), rhs)
    # X_t ≈ [R − c, 1] sol[t]: sol[t] = [L_tᵀ; u_tᵀ]; fold the centring into the translation.
    lin = jnp.swapaxes(sol[:, :3, :], 1, 2)
    trans = sol[:, 3, :] - jnp.einsum("fij,j->fi", lin, c)
    top = jnp.concatenate([lin, trans[:, :, None]], axis=2)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], frames.dtype), (top.shape[0], 1, 4))
    return jnp.concatenate([top, bottom], axis=1)


@jax.jit
def apply_affine(affine: Affines, points: Frames) -> Float[Array, "F V 3"]:
    """X_t = A_t p for each frame's points."""
    a = jnp.asarray(affine)
    return jnp.einsum("fij,fvj->fvi", a[:, :3, :3], jnp.asarray(points)) + a[:, None, :3, 3]


@jax.jit
def normalise_frames(frames: Frames, affine: Affines) -> Float[Array, "F V 3"]:
    """Y_t = A_t⁻¹ X_t (solving with each 3×3 linear part, never forming the inverse)."""
    a = jnp.asarray(affine)
    shifted = jnp.asarray(frames) - a[:, None, :3, 3]
    return jnp.linalg.solve(a[:, None, :3, :3], shifted[..., None])[..., 0]
