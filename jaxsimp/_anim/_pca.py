"""Principal component analysis of one coordinate axis of an animation (thesis §5.1, §3.7).

For the matrix D = Y_a − m_a [F, V] (frames × vertices, centred over frames) the bases are the
right singular vectors of D and the coefficients its left singular vectors times the singular
values (a thin SVD costs O(min(F, V)² · max(F, V)), like the Gram-matrix route, F ≪ V).

The SVD carries its own JVP (`jax.custom_jvp`; the rule of Townsend 2016, "Differentiating
the singular value decomposition", as in JAX) with its two divisions guarded: the factor
1/(s_j² − s_i²) becomes d / (d² + ε²) and 1/s_i becomes s_i / (s_i² + ε'²), ε = √eps · s_0²,
ε' = √eps · s_0 (relative (ε/d)² from exact for distinct, nonzero singular values). So an axis
of zero variance, or repeated singular values, has finite gradients; the forward values are
LAPACK's, untouched.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._types import ArrayLike


def _guarded_inverse(d: Array, eps2: Array) -> Array:
    den = d * d + eps2
    return jnp.where(den > 0, d / jnp.where(den > 0, den, 1.0), 0.0)


@jax.custom_jvp
def _svd(d: Array) -> tuple[Array, Array, Array]:
    u, s, vt = jnp.linalg.svd(d, full_matrices=False)
    return u, s, vt


@_svd.defjvp
def _svd_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    u, s, vt = _svd(a)
    v = vt.T
    dp = u.T @ da @ v
    eps = jnp.finfo(s.dtype).eps
    s0 = s[0]
    s2 = s * s
    f = _guarded_inverse(s2[None, :] - s2[:, None], eps * (s0 * s0) ** 2)
    f = f * (1.0 - jnp.eye(s.shape[0], dtype=s.dtype))
    s_inv = _guarded_inverse(s, eps * s0 * s0)
    du = u @ (f * (dp * s[None, :] + (dp * s[None, :]).T))
    dv = v @ (f * (dp * s[:, None] + (dp * s[:, None]).T))
    m, n = a.shape
    if m > n:
        dav = da @ v
        du = du + (dav - u @ (u.T @ dav)) * s_inv[None, :]
    if n > m:
        dau = da.T @ u
        dv = dv + (dau - v @ (vt @ dau)) * s_inv[None, :]
    return (u, s, vt), (du, jnp.diagonal(dp), dv.T)


@jax.jit
def axis_pca(
    data: Float[ArrayLike, "F V"],
) -> tuple[Float[Array, " V"], Float[Array, " R"], Float[Array, "R V"], Float[Array, "F R"]]:
    """PCA of `data` [F, V]: (mean [V], variances [R], unit bases [R, V], coefficients [F, R]).

    R = min(F, V). Components are sorted by decreasing variance (squared singular value);
    each basis has its largest-magnitude entry positive, so the result is deterministic.
    Components of zero variance have zero bases and coefficients. Differentiable, with
    finite gradients for a constant axis or repeated singular values (module docstring).
    """
    y = jnp.asarray(data)
    mean = y.mean(axis=0)
    d = y - mean
    # A thin SVD rather than the eigenvectors of a Gram matrix: the Gram matrix squares the
    # condition number, and in float32 it loses every component below ~3e-4 of the largest.
    u, s, vt = _svd(d)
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
