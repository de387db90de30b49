"""Principal component analysis of one coordinate axis of an animation (thesis §5.1, §3.7).

For the matrix D = Y_a − m_a [F, V] (frames × vertices, centred over frames) the bases are the
right singular vectors of D and the coefficients its left singular vectors times the singular
values (a thin SVD costs O(min(F, V)² · max(F, V)), like the Gram-matrix route, F ≪ V).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._types import ArrayLike


@jax.jit
def axis_pca(
    data: Float[ArrayLike, "F V"],
) -> tuple[Float[Array, " V"], Float[Array, " R"], Float[Array, "R V"], Float[Array, "F R"]]:
    """PCA of `data` [F, V]: (mean [V], variances [R], unit bases [R, V], coefficients [F, R]).

    R = min(F, V). Components are sorted by decreasing variance (squared singular value);
    each basis has its largest-magnitude entry positive, so the result is deterministic.
    Components of zero variance have zero bases and coefficients.
    """
    y = jnp.asarray(data)
    mean = y.mean(axis=0)
    d = y - mean
    # A thin SVD rather than the eigenvectors of a Gram matrix: the Gram matrix squares the
    # condition number, and in float32 it loses every component below ~3e-4 of the largest.
    u, s, vt = jnp.linalg.svd(d, full_matrices=False)
    # The SVD is accurate to about eps·s[0]; below that a component is rounding noise. (The
    # rank tolerance eps·max(F, V)·s[0] would drop real components of long, detailed clips.)
    keep = s > 16 * jnp.finfo(d.dtype).eps * jnp.maximum(s[0], jnp.finfo(d.dtype).tiny)
    bases = jnp.where(keep[:, None], vt, 0.0)
    pivot = jnp.take_along_axis(bases, jnp.argmax(jnp.abs(bases), axis=1)[:, None], axis=1)
    bases = bases * jnp.where(pivot < 0, -1.0, 1.0)
    coeffs = d @ bases.T
    return mean, jnp.where(keep, s**2, 0.0), bases, coeffs


@jax.jit
def pca_frames(
    mean: Float[ArrayLike, "V 3"],
    bases: tuple[Float[ArrayLike, "Kx V"], Float[ArrayLike, "Ky V"], Float[ArrayLike, "Kz V"]],
    coeffs: tuple[Float[ArrayLike, "F Kx"], Float[ArrayLike, "F Ky"], Float[ArrayLike, "F Kz"]],
    affine: Float[ArrayLike, "F 4 4"],
) -> Float[Array, "F V 3"]:
    """Frames P_t = A_t (M + Σ_i c_{t,i} B_i), per axis; differentiable in every argument.

    jit-compiled; `jax.vmap` over a leading clip axis of every argument decodes a batch of clips.
    """
    mean = jnp.asarray(mean)
    normalised = jnp.stack(
        [mean[:, a] + jnp.asarray(coeffs[a]) @ jnp.asarray(bases[a]) for a in range(3)], axis=-1
    )
    a = jnp.asarray(affine)
    # Three broadcast multiply-adds, not an einsum: XLA lowers the batched 3×3 einsum to tiny
    # matmuls (10–40 ms on the shared sequences), while this fuses into one pass (≈1 ms).
    mix = a[:, None, :3, 3] + a[:, None, :3, 0] * normalised[..., 0:1]
    return mix + a[:, None, :3, 1] * normalised[..., 1:2] + a[:, None, :3, 2] * normalised[..., 2:3]
