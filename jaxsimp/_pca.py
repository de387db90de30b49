"""Principal component analysis of one coordinate axis of an animation (thesis §5.1, §3.7).

For the matrix D = Y_a − m_a [F, V] (frames × vertices, centred over frames) the bases are the
right singular vectors, found from the smaller of the two Gram matrices: D Dᵀ [F, F] when
F ≤ V (the usual case, F ≪ V), else Dᵀ D [V, V].
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._types import ArrayLike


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
    n_frames, n_vertices = d.shape
    if n_frames <= n_vertices:
        w, u = jnp.linalg.eigh(d @ d.T)
        w, u = w[::-1], u[:, ::-1]
        keep = w > jnp.finfo(d.dtype).eps * n_frames * jnp.maximum(w[0], jnp.finfo(d.dtype).tiny)
        sigma = jnp.sqrt(jnp.where(keep, w, 1.0))
        bases = jnp.where(keep[:, None], (u.T @ d) / sigma[:, None], 0.0)
    else:
        w, v = jnp.linalg.eigh(d.T @ d)
        w, v = w[::-1][:n_frames], v[:, ::-1][:, :n_frames]
        keep = w > jnp.finfo(d.dtype).eps * n_vertices * jnp.maximum(w[0], jnp.finfo(d.dtype).tiny)
        bases = jnp.where(keep[:, None], v.T, 0.0)
    pivot = jnp.take_along_axis(bases, jnp.argmax(jnp.abs(bases), axis=1)[:, None], axis=1)
    bases = bases * jnp.where(pivot < 0, -1.0, 1.0)
    coeffs = d @ bases.T
    return mean, jnp.where(keep, w, 0.0), bases, coeffs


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
    normalised = jnp.stack([mean[:, a] + jnp.asarray(coeffs[a]) @ jnp.asarray(bases[a]) for a in range(3)], axis=-1)
    a = jnp.asarray(affine)
    return jnp.einsum("fij,fvj->fvi", a[:, :3, :3], normalised) + a[:, None, :3, 3]
