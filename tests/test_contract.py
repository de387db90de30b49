"""The README's contract: every function it marks differentiable works under jit and vmap,
follows the input's float dtype, and its gradient equals central finite differences in x64;
on degenerate inputs (regular grids, a static axis, repeated singular values, duplicate
points) the gradients are finite."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import apca
import jaxsimp
from jaxsimp import internal

RNG = np.random.default_rng(13)
POINTS = RNG.normal(size=(24, 3)) * [1.0, 0.7, 0.3]
NB = np.asarray(jaxsimp.knn(POINTS, k=6, distances=False)[0], np.int32)
NORMALS = np.asarray(jaxsimp.estimate_normals(POINTS, k=6)[0], np.float64)
FRAMES = RNG.normal(size=(4, 10, 3))
REFERENCE = RNG.normal(size=(10, 3))
AFFINE = np.asarray(jaxsimp.fit_affine(FRAMES + 3.0 * REFERENCE, REFERENCE), np.float64)


def _outer(v):
    """v vᵀ: invariant under the arbitrary sign of an eigenvector."""
    return v[..., :, None] * v[..., None, :]


def _hoods(p):
    centred = p - p.mean(axis=1, keepdims=True)
    return jnp.einsum("bki,bkj->bij", centred, centred)


def _record():
    frames, _ = jaxsimp.procedural_animation(n_frames=5, rings=4, segments=4, shear=0.1)
    return apca.decode(apca.encode(frames, bases=(2, 2, 1)))


def _pca_params():
    return {
        "mean": RNG.normal(size=(10, 3)),
        "bases": tuple(RNG.normal(size=(k, 10)) for k in (2, 1, 3)),
        "coeffs": tuple(RNG.normal(size=(4, k)) for k in (2, 1, 3)),
        "affine": AFFINE,
    }


def _skinning():
    c = internal.skinned_character(n_frames=3, n_joints=3, n_vertices=15, influences=2)
    return jaxsimp.Skinning(
        rest=np.asarray(c.rest, np.float64),
        indices=c.indices,
        weights=np.asarray(c.weights, np.float64),
        rotations=np.asarray(c.rotations, np.float64),
        translations=np.asarray(c.translations, np.float64),
    )


def _rotations():
    q = RNG.normal(size=(3, 2, 4))
    return np.asarray(apca.quaternion_matrices(q), np.float64)


def _c(constant, x):
    """A float constant in x's dtype: NumPy float64 closed over would be cast by jit according
    to the x64 state, which the jit cache does not tell apart."""
    return jnp.asarray(constant, x.dtype)


# name: (function of one pytree argument, that argument as float64 NumPy)
CASES = {
    "fit_affine": (lambda x: jaxsimp.fit_affine(x, _c(REFERENCE, x)), FRAMES),
    "fit_affine(reference)": (lambda r: jaxsimp.fit_affine(_c(FRAMES, r), r), REFERENCE),
    "apply_affine": (lambda x: jaxsimp.apply_affine(_c(AFFINE, x), x), FRAMES),
    "normalise_frames": (lambda x: jaxsimp.normalise_frames(x, _c(AFFINE, x)), FRAMES),
    "axis_pca": (jaxsimp.axis_pca, RNG.normal(size=(6, 9))),
    "pca_frames": (lambda p: jaxsimp.pca_frames(**p), _pca_params()),
    "eigh3_smallest": (
        lambda p: (lambda lam, v: (lam, _outer(v)))(*internal.eigh3_smallest(_hoods(p))),
        RNG.normal(size=(5, 6, 3)),
    ),
    "covariance_eigh": (
        lambda p: (lambda w, v: (w, _outer(v[..., 0]), _outer(v[..., 2])))(
            *internal.covariance_eigh(p, NB)
        ),
        POINTS,
    ),
    "pca_normals": (
        lambda p: (lambda n, s: (_outer(n), s))(*jaxsimp.pca_normals(p, NB)),
        POINTS,
    ),
    "surface_variation": (jaxsimp.surface_variation, RNG.random((7, 3)) + 0.1),
    "shape_operator": (lambda p: jaxsimp.shape_operator(p, _c(NORMALS, p), NB)[2:], POINTS),
    "dso_from_points": (lambda p: jaxsimp.dso_from_points(p, NB, _c(NORMALS, p))[2:], POINTS),
    "apca.jax_frames": (apca.jax_frames, _record()),
    "skin_frames": (jaxsimp.skin_frames, _skinning()),
    "rotation_quaternions": (jaxsimp.rotation_quaternions, _rotations()),
    # Losses (branch `losses`) join this table when merged.
}


def _loss(fn, weights):
    def loss(x):
        leaves = jax.tree_util.tree_leaves(fn(x))
        return sum(jnp.sum(w * leaf) for w, leaf in zip(weights, leaves))

    return loss


def _weights(fn, x):
    rng = np.random.default_rng(0)
    shapes = jax.tree_util.tree_leaves(jax.eval_shape(fn, x))
    return [rng.normal(size=leaf.shape) for leaf in shapes]


def _as(x, dtype):
    return jax.tree_util.tree_map(lambda a: jnp.asarray(a, dtype), x)


def _dtypes(fn, x):
    return {leaf.dtype for leaf in jax.tree_util.tree_leaves(jax.eval_shape(fn, x))}


@pytest.mark.parametrize("name", CASES)
def test_jit_vmap_dtype_and_gradient_vs_central_differences(name):
    fn, x0 = CASES[name]
    assert _dtypes(fn, _as(x0, jnp.float32)) == {jnp.dtype("float32")}
    with jax.enable_x64(True):
        x = _as(x0, jnp.float64)
        assert _dtypes(fn, x) == {jnp.dtype("float64")}
        weights = _weights(fn, x)
        y = jax.tree_util.tree_map(lambda a: a * 1.1 + 0.01, x)
        batch = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), x, y)
        # One compiled function (the compiles dominate): value and gradient, and the vmap.
        step = jax.jit(lambda x, b: (jax.value_and_grad(_loss(fn, weights))(x), jax.vmap(fn)(b)))
        (_, grad), out = step(x, batch)
        # vmap over two inputs equals a loop (through the weighted sum of each output).
        got = jax.tree_util.tree_leaves(out)
        for i, xi in enumerate((x, y)):
            total = sum(jnp.sum(w * leaf[i]) for w, leaf in zip(weights, got))
            np.testing.assert_allclose(total, step(xi, batch)[0][0], rtol=1e-10, atol=1e-10)
        flat, unravel = ravel_pytree(x)
        g = ravel_pytree(grad)[0]
        rng = np.random.default_rng(1)
        h = 1e-6
        for _ in range(2):
            d = jnp.asarray(rng.normal(size=flat.shape))
            plus, minus = (step(unravel(flat + e * h * d), batch)[0][0] for e in (1, -1))
            np.testing.assert_allclose(float(g @ d), float((plus - minus) / (2 * h)), rtol=2e-6)


def _grid(n, jitter=0.0):
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2).astype(np.float64)
    x = np.c_[g, np.zeros(len(g))]
    return (x + jitter * np.random.default_rng(2).normal(size=x.shape)).astype(np.float32)


def _finite(fn, x):
    g = jax.grad(lambda p: sum(jnp.sum(leaf) for leaf in jax.tree_util.tree_leaves(fn(p))))(x)
    return all(np.isfinite(np.asarray(leaf)).all() for leaf in jax.tree_util.tree_leaves(g))


@pytest.mark.parametrize("jitter", [0.0, 1e-4])
def test_point_gradients_are_finite_on_a_regular_grid(jitter):
    x = jnp.asarray(_grid(8, jitter))
    nb = jnp.asarray(jaxsimp.knn(np.asarray(x), k=8, distances=False)[0])
    up = jnp.tile(jnp.array([0.0, 0.0, 1.0]), (x.shape[0], 1))
    # σ (NaN alone before), the normals, LAPACK's eigenvectors, the DSO through them: one
    # gradient, finite only if each term's is.
    assert _finite(
        lambda p: [
            jaxsimp.pca_normals(p, nb),
            internal.covariance_eigh(p, nb),
            jaxsimp.dso_from_points(p, nb, up)[2:],
        ],
        x,
    )


def test_point_gradients_are_finite_on_duplicate_and_collinear_points():
    dup = jnp.asarray(np.repeat(RNG.normal(size=(4, 3)), 6, axis=0), jnp.float32)
    nb = jnp.asarray(jaxsimp.knn(np.asarray(dup) + 1e-3 * RNG.normal(size=dup.shape), k=5)[0])
    line = jnp.asarray(np.outer(np.arange(24.0), [1.0, 2.0, 0.5]), jnp.float32)
    for x in (dup, line):
        assert _finite(lambda p: [jaxsimp.pca_normals(p, nb), internal.covariance_eigh(p, nb)], x)
    assert _finite(lambda c: internal.eigh3_smallest(c), jnp.zeros((2, 3, 3)))


def test_axis_pca_gradients_are_finite_on_static_and_repeated_components():
    static = jnp.zeros((8, 12))
    u, _ = np.linalg.qr(RNG.normal(size=(8, 3)))
    v, _ = np.linalg.qr(RNG.normal(size=(12, 3)))
    repeated = jnp.asarray(u @ np.diag([2.0, 2.0, 1.0]) @ v.T, jnp.float32)
    for data in (static, repeated, static.at[:, 3].set(1.0)):
        assert _finite(jaxsimp.axis_pca, data)
    # A clip with one static axis decodes through pca_frames with finite gradients, too.
    frames = jnp.asarray(RNG.normal(size=(6, 10, 3)), jnp.float32).at[:, :, 2].set(0.5)
    assert _finite(lambda f: [jaxsimp.axis_pca(f[:, :, a]) for a in range(3)], frames)


@pytest.mark.parametrize("offset", [1e4, 1e5])
def test_fit_affine_far_from_the_origin_in_float32_is_near_float64_least_squares(offset):
    frames, _ = jaxsimp.procedural_animation(n_frames=16, shear=0.1, seed=3)
    x32 = (np.asarray(frames, np.float64) + offset).astype(np.float32)
    ref32 = x32.mean(axis=0)
    x, ref = x32.astype(np.float64), ref32.astype(np.float64)

    def residual(a):
        fit = np.einsum("fij,vj->fvi", a[:, :3, :3], ref) + a[:, None, :3, 3]
        return np.sqrt(np.mean((x - fit) ** 2))

    with jax.enable_x64(True):
        best = residual(np.asarray(jaxsimp.fit_affine(x, ref)))
    got = residual(np.asarray(jaxsimp.fit_affine(x32, ref32), np.float64))
    assert got <= best * (1 + 1e-3)


def test_host_steps_state_their_dtype():
    nrm32, sigma32, _ = jaxsimp.estimate_normals(POINTS.astype(np.float32), k=6)
    assert nrm32.dtype == sigma32.dtype == np.float32
    with jax.enable_x64(True):
        nrm, sigma, nb = jaxsimp.estimate_normals(POINTS, k=6)
        assert nrm.dtype == sigma.dtype == np.float64
        np.testing.assert_array_equal(nb, NB)
        ref = np.asarray(jaxsimp.pca_normals(POINTS, NB)[1])
        np.testing.assert_allclose(sigma, ref, rtol=1e-12)  # computed in float64
    np.testing.assert_allclose(np.abs(np.sum(nrm * nrm32, axis=1)), 1.0, atol=1e-5)
    # simplify's checks round once to float32, the precision of all its steps (documented).
    checked = internal.check_points(POINTS)
    assert checked.dtype == np.float32
    np.testing.assert_array_equal(checked, POINTS.astype(np.float32))
