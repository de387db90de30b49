"""The JAX decoder: a `Record` as device arrays and its frames through `jaxsimp.pca_frames`."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsimp import pca_frames

from ._record import Record


def jax_frames(
    record: Record, start: int = 0, stop: int | None = None, *, dtype=jnp.float32
) -> jax.Array:
    """Frames [start, stop) of `record` decoded with the jit-compiled, differentiable JAX path.

    For gradients w.r.t. the dequantised parameters, or a batch of clips, call
    `jaxsimp.pca_frames(mean, bases, coeffs, affine)` directly (it is `jax.vmap`-able).
    """
    n = record.n_frames
    stop = n if stop is None else stop
    if not 0 <= start <= stop <= n:
        raise ValueError(f"frame range [{start}, {stop}) must lie within [0, {n}]")
    cast = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return pca_frames(
        cast(record.mean),
        tuple(cast(b) for b in record.bases),
        tuple(cast(c[start:stop]) for c in record.coeffs),
        cast(record.affine[start:stop]),
    )
