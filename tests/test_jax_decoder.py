"""The JAX decoder: equal to NumPy, jit == eager, vmap == loop, gradients == finite differences."""

import jax
import jax.numpy as jnp
import numpy as np

import apca
import jaxsimp


def _record():
    frames, _ = jaxsimp.procedural_animation(n_frames=12, rings=6, segments=5, shear=0.1)
    return apca.decode(apca.encode(frames, bases=(2, 3, 1)))


def _params(rec, dtype=jnp.float32):
    cast = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return (
        cast(rec.mean),
        tuple(map(cast, rec.bases)),
        tuple(map(cast, rec.coeffs)),
        cast(rec.affine),
    )


def test_jax_equals_numpy_and_random_access():
    rec = _record()
    np.testing.assert_allclose(np.asarray(apca.jax_frames(rec)), apca.decode_frames(rec), atol=2e-6)
    np.testing.assert_allclose(
        np.asarray(apca.jax_frames(rec, 3, 8)), apca.decode_frames(rec, 3, 8), atol=2e-6
    )


def test_jit_equals_eager():
    params = _params(_record())
    with jax.disable_jit():
        eager = jaxsimp.pca_frames(*params)
    np.testing.assert_allclose(jaxsimp.pca_frames(*params), eager, atol=1e-6)


def test_vmap_over_clips_equals_loop():
    a, b = _params(_record()), _params(_record())
    b = (b[0] * 1.5, b[1], tuple(c * 0.5 for c in b[2]), b[3])
    batch = jax.tree_util.tree_map(lambda x, y: jnp.stack([x, y]), a, b)
    out = jax.vmap(jaxsimp.pca_frames)(*batch)
    np.testing.assert_allclose(out[0], jaxsimp.pca_frames(*a), atol=1e-6)
    np.testing.assert_allclose(out[1], jaxsimp.pca_frames(*b), atol=1e-6)


def test_gradient_matches_finite_differences():
    mean, bases, coeffs, affine = _params(_record(), jnp.float32)
    rng = np.random.default_rng(1)
    weight = jnp.asarray(rng.standard_normal((12, 30, 3)), jnp.float32)

    def loss(mean, bases, coeffs, affine):
        return jnp.sum(weight * jaxsimp.pca_frames(mean, bases, coeffs, affine))

    grads = jax.grad(loss, argnums=(0, 1, 2, 3))(mean, bases, coeffs, affine)
    # The loss is linear in each argument separately, so central differences with a large
    # step are exact up to rounding: compare along random directions.
    args = [mean, bases, coeffs, affine]
    for i in range(4):
        direction = jax.tree_util.tree_map(
            lambda x: jnp.asarray(rng.standard_normal(x.shape), x.dtype), args[i]
        )
        h = 1e-2
        plus = list(args)
        minus = list(args)
        plus[i] = jax.tree_util.tree_map(lambda x, d: x + h * d, args[i], direction)
        minus[i] = jax.tree_util.tree_map(lambda x, d: x - h * d, args[i], direction)
        fd = (loss(*plus) - loss(*minus)) / (2 * h)
        analytic = sum(
            jnp.vdot(g, d)
            for g, d in zip(
                jax.tree_util.tree_leaves(grads[i]), jax.tree_util.tree_leaves(direction)
            )
        )
        np.testing.assert_allclose(float(analytic), float(fd), rtol=2e-3)


def test_record_is_a_pytree_jit_and_vmap_of_jax_frames():
    rec = _record()
    leaves, treedef = jax.tree_util.tree_flatten(rec)
    assert len(leaves) == 1 + 3 + 3 + 1  # mean, bases, coeffs, affine; the rest is static
    np.testing.assert_array_equal(jax.jit(apca.jax_frames)(rec), apca.jax_frames(rec))
    other = jax.tree_util.tree_map(lambda a: 0.5 * a, rec)
    assert other.faces is rec.faces and other.params == rec.params
    batch = jax.tree_util.tree_map(lambda *a: np.stack(a), rec, other)
    out = jax.jit(jax.vmap(apca.jax_frames))(batch)
    np.testing.assert_allclose(out[0], apca.jax_frames(rec), atol=1e-6)
    np.testing.assert_allclose(out[1], apca.jax_frames(other), atol=1e-6)
    grad = jax.grad(lambda r: jnp.sum(apca.jax_frames(r, 2, 5) ** 2))(rec)
    assert isinstance(grad, apca.Record) and grad.mean.shape == rec.mean.shape
    assert not np.asarray(grad.coeffs[0][:2]).any() and np.asarray(grad.coeffs[0][2:5]).any()


def test_jax_frames_follows_x64():
    rec = _record()
    assert apca.jax_frames(rec).dtype == jnp.float32
    with jax.enable_x64(True):
        frames = apca.jax_frames(rec)
        assert frames.dtype == jnp.float64
        y = np.stack([rec.mean[:, a] + rec.coeffs[a] @ rec.bases[a] for a in range(3)], -1)
        exact = np.einsum("fij,fvj->fvi", rec.affine[:, :3, :3], y) + rec.affine[:, None, :3, 3]
        np.testing.assert_allclose(frames, exact, rtol=0, atol=1e-12)
        assert apca.jax_frames(rec, dtype=jnp.float32).dtype == jnp.float32
