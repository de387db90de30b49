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
    # Centre the reference and every frame before forming the normal equations: then the
    # translation decouples (Σ (r − c) = 0) and the 3×3 system sees only the shape, not its
    # offset, which far from the origin cancels catastrophically in float32 (9 % above the
    # optimal residual at 1e4 units, 4.5× at 1e5). Each centroid is taken relative to the
    # first point, so the subtraction is exact (Sterbenz) and the mean adds no large terms.
    ref0 = ref - ref[0]
    rc = ref0 - ref0.mean(axis=0)
    x0 = frames - frames[:, :1]
    xbar = x0.mean(axis=1)
    xc = x0 - xbar[:, None]
    gram = rc.T @ rc
    rhs = jnp.einsum("vi,fvj->fij", rc, xc)  # [F, 3, 3]
    sol = jnp.linalg.solve(jnp.broadcast_to(gram, rhs.shape[:1] + gram.shape), rhs)
    lin = jnp.swapaxes(sol, 1, 2)  # X_t − x̄_t ≈ L_t (R − c)
    # t = x̄_t − L_t c, folded as (x̄_t − c) − (L_t − I) c: both terms small when L_t ≈ I.
    c = ref[0] + ref0.mean(axis=0)
    shift = (frames[:, 0] - ref[0]) + (xbar - ref0.mean(axis=0))
    eye = jnp.eye(3, dtype=frames.dtype)
    trans = shift - jnp.einsum("fij,j->fi", lin - eye, c)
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
