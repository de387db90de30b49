"""Guards that keep gradients finite where the plain expression has a singular derivative.

The "double where": the unsafe branch's input is replaced before the singular operation, so
neither the value nor the cotangent of the branch that is not taken can be inf or NaN (JAX
FAQ, "gradients contain NaN where using where").
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array


def safe_sqrt(x: Array) -> Array:
    """√x with value and gradient 0 at x ≤ 0 (duplicate points, zero residuals)."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def safe_norm(v: Array, *, axis: int = -1) -> Array:
    """Euclidean norm along `axis` with gradient 0 (not NaN) at the zero vector."""
    return safe_sqrt(jnp.sum(v * v, axis=axis))


def safe_divide(num: Array, den: Array) -> Array:
    """num / den where den ≠ 0, else 0 (and a zero gradient there)."""
    ok = den != 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def float_dtype(*arrays) -> jnp.dtype:
    """The floating dtype the inputs promote to: float64 stays float64 under x64."""
    return jnp.result_type(*[jnp.asarray(a).dtype for a in arrays], jnp.float32)
