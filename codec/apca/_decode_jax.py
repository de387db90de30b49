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
    bases = tuple(cast(b) for b in record.bases)
    coeffs = tuple(cast(c[start:stop]) for c in record.coeffs)
    if record.skin is None:
        return pca_frames(cast(record.mean), bases, coeffs, cast(record.affine[start:stop]))
    identity = jnp.broadcast_to(jnp.eye(4, dtype=dtype), (stop - start, 4, 4))
    shapes = pca_frames(cast(record.mean), bases, coeffs, identity)
    skin = record.skin
    m = jnp.concatenate(
        [
            _rotations(cast(skin.rotations[start:stop])),
            cast(skin.translations[start:stop])[..., None],
        ],
        axis=-1,
    )
    weights, indices = cast(skin.weights), jnp.asarray(skin.indices)

    def frame(args):
        # Per vertex the blended bone matrix sum_k w_k [R|tau]_b, then one 3 × 4 product.
        mf, y = args
        blend = jnp.einsum("vk,vkij->vij", weights, mf[indices])
        return jnp.einsum("vij,vj->vi", blend[..., :3], y) + blend[..., 3]

    # A few frames at a time: the gathered [V, K, 3, 4] matrices of every frame at once would
    # take F·V·K·12 values (545 MB in float64 for a 201-frame, 7k-vertex clip).
    skinned = jax.lax.map(frame, (m, shapes), batch_size=_FRAMES)
    affine = cast(record.affine[start:stop])
    return jnp.einsum("fij,fvj->fvi", affine[:, :3, :3], skinned) + affine[:, None, :3, 3]


_FRAMES = 8


def _rotations(q: jax.Array) -> jax.Array:
    """`apca._record.quaternion_matrices` in JAX: a rotation for any non-zero q (s = 2 / |q|²,
    s = 0 at q = 0 with a zero gradient there)."""
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    n = w * w + x * x + y * y + z * z
    s = jnp.where(n > 0, 2.0 / jnp.where(n > 0, n, 1.0), 0.0)
    rows = [
        [1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
        [s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)],
        [s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)
