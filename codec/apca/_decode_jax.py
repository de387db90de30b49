"""The JAX decoder: a `Record` as device arrays and its frames through `jaxsimp.pca_frames`."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxsimp import pca_frames

from ._record import Record, register_pytree

register_pytree()


def jax_frames(record: Record, start: int = 0, stop: int | None = None, *, dtype=None) -> jax.Array:
    """Frames [start, stop) of `record` decoded with the jit-compiled, differentiable JAX path.

    dtype: of the computation and the result; by default the record's (float64 records give
    float64 frames when x64 is enabled, float32 otherwise). A `Record` is a pytree (arrays as
    leaves), so `jax.jit(apca.jax_frames)(record)` compiles the decode, `jax.grad` of a loss of
    the frames differentiates the dequantised parameters, and `jax.vmap(apca.jax_frames)` over
    records stacked leaf by leaf (same V, k and F) decodes a batch; start and stop are static.
    """
    n = record.n_frames
    stop = n if stop is None else stop
    if not 0 <= start <= stop <= n:
        raise ValueError(f"frame range [{start}, {stop}) must lie within [0, {n}]")
    if dtype is None:
        dtype = jnp.result_type(record.mean, jnp.float32)
    cast = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return pca_frames(
        cast(record.mean),
        tuple(cast(b) for b in record.bases),
        tuple(cast(c[start:stop]) for c in record.coeffs),
        cast(record.affine[start:stop]),
    )
