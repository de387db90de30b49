"""KG error and vertex RMS / max error as JAX losses, with the README's definitions.

- KG = 100 · ‖X − X̂‖_F / ‖X − E(X)‖_F, E(X) each frame's vertex centroid repeated over its
  vertices (Karni & Gotsman 2004, the meshcompression.org reading); 0 for X̂ = X, and for a
  clip without spread (‖X − E(X)‖ = 0) 0 or inf as `jaxsimp.kg_error` gives.
- RMS = 100 · √(Σ ‖x − x̂‖² / (F·V)) / d and max = 100 · max ‖x − x̂‖ / d, d the bounding-box
  diagonal of all vertices of all frames of X (1 where it is 0).

These are the same figures as the host `kg_error` / `vertex_errors` (NumPy float64), as
jittable, differentiable functions in the inputs' dtype; square roots are guarded so the
gradient at a lossless X̂ is 0, not NaN. Differentiable in both arguments.

Based on: Karni & Gotsman 2004, "Compression of soft-body animation sequences" (Computers &
Graphics 28(1)); thesis ch. 5 (the error measures of the animation codec).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._types import ArrayLike, Frames
from ._safe import float_dtype, safe_sqrt

# Its own dimension names, so that a shape mismatch reaches our message naming both shapes.
OtherFrames = Float[ArrayLike, "G W 3"]


def _pair(original, decoded) -> tuple[Array, Array]:
    dtype = float_dtype(original, decoded)
    x, y = jnp.asarray(original, dtype), jnp.asarray(decoded, dtype)
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ValueError(f"original must have shape [F, V, 3], got {x.shape}")
    if y.shape != x.shape:
        raise ValueError(f"decoded shape {y.shape} differs from original shape {x.shape}")
    return x, y


def _diagonal(x: Array) -> Array:
    flat = x.reshape(-1, 3)
    d = safe_sqrt(jnp.sum((flat.max(axis=0) - flat.min(axis=0)) ** 2))
    return jnp.where(d > 0, d, 1.0)


@jax.jit
def kg_loss(original: Frames, decoded: OtherFrames) -> Float[Array, ""]:
    """KG error in percent of `decoded` [F, V, 3] against `original` [F, V, 3] (jit, grad)."""
    x, y = _pair(original, decoded)
    err = jnp.sum((x - y) ** 2)
    centred = x - x.mean(axis=1, keepdims=True)
    spread = jnp.sum(centred * centred)
    ratio = err / jnp.where(spread > 0, spread, 1.0)
    kg = 100.0 * safe_sqrt(ratio)
    return jnp.where(spread > 0, kg, jnp.where(err > 0, jnp.inf, 0.0))


@jax.jit
def vertex_rms_loss(original: Frames, decoded: OtherFrames) -> Float[Array, ""]:
    """RMS vertex error in percent of the bounding-box diagonal of `original` (jit, grad)."""
    x, y = _pair(original, decoded)
    return 100.0 * safe_sqrt(jnp.mean(jnp.sum((x - y) ** 2, -1))) / _diagonal(x)


@jax.jit
def vertex_max_loss(original: Frames, decoded: OtherFrames) -> Float[Array, ""]:
    """Max vertex error in percent of the bounding-box diagonal of `original` (jit, grad)."""
    x, y = _pair(original, decoded)
    return 100.0 * safe_sqrt(jnp.max(jnp.sum((x - y) ** 2, -1))) / _diagonal(x)
