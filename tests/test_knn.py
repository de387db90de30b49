"""Device kNN (tiled top-k and the cKDTree callback) against the host index, and the jitted
points → neighbours → normals → DSO / point-to-plane loss pipeline."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxsimp


def _brute(queries, points, k, exclude_self):
    d = np.sum((queries[:, None] - points[None]) ** 2, -1)
    if exclude_self:
        np.fill_diagonal(d, np.inf)
    idx = np.argsort(d, axis=1, kind="stable")[:, :k]
    return idx, np.take_along_axis(d, idx, 1)


def test_tiled_and_kdtree_knn_match_the_host_index():
    rng = np.random.default_rng(0)
    x = rng.random((300, 3))
    host, dist = jaxsimp.knn(x, k=6)
    with jax.enable_x64(True):
        # 300 = 4 tiles of 64 and a remainder of 44.
        idx, sq = jaxsimp.knn_points(x, k=6, tile=64)
        np.testing.assert_array_equal(idx, host)
        np.testing.assert_allclose(sq, dist**2, rtol=1e-12)
        assert sq.dtype == jnp.float64
        idx_kd, sq_kd = jaxsimp.knn_points(x, k=6, method="kdtree")
        np.testing.assert_array_equal(idx_kd, host)
        np.testing.assert_allclose(sq_kd, sq)
    # float32: the same neighbours up to near-ties, the same distances to float32 rounding.
    idx32, sq32 = jaxsimp.knn_points(x.astype(np.float32), k=6, tile=64)
    assert sq32.dtype == jnp.float32
    assert np.mean(np.asarray(idx32) == host) > 0.99
    np.testing.assert_allclose(sq32, dist**2, rtol=1e-4, atol=1e-7)


def test_knn_queries_masks_vmap_and_duplicates():
    rng = np.random.default_rng(1)
    x = rng.random((200, 3)).astype(np.float32)
    q = rng.random((70, 3)).astype(np.float32)
    idx, sq = jaxsimp.knn_points(x, q, k=4, tile=32)
    want_i, want_d = _brute(q, x, 4, False)
    np.testing.assert_array_equal(idx, want_i)
    np.testing.assert_allclose(sq, want_d, rtol=1e-5, atol=1e-7)
    # Padding masks: invalid points are never neighbours.
    valid = np.arange(200) < 150
    idx_v, _ = jaxsimp.knn_points(x, q, k=4, valid=valid, tile=32)
    np.testing.assert_array_equal(idx_v, _brute(q, x[:150], 4, False)[0])
    # vmap over a batch of clouds equals a loop (tiled and through the host callback).
    clouds = rng.random((3, 200, 3)).astype(np.float32)
    for method in ("tiled", "kdtree"):
        batch = jax.vmap(lambda c: jaxsimp.knn_points(c, k=4, tile=32, method=method)[0])(clouds)
        for c, got in zip(clouds, batch):
            np.testing.assert_array_equal(got, jaxsimp.knn(c, k=4, distances=False)[0])
    # A duplicate: its twin is a neighbour at distance 0, and the gradient stays finite.
    x[7] = x[3]
    idx, sq = jaxsimp.knn_points(x, k=4, tile=32)
    assert idx[3, 0] == 7 and idx[7, 0] == 3 and float(sq[3, 0]) == 0.0
    g = jax.grad(lambda p: jnp.sum(jnp.sqrt(jaxsimp.knn_points(p, k=4, tile=32)[1] + 1e-12)))(x)
    assert np.isfinite(np.asarray(g)).all()


def _ellipsoid(n):
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    s = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)
    return s * [1.0, 0.8, 0.6]


def test_points_to_dso_and_point_to_plane_loss_is_one_jitted_function():
    x = _ellipsoid(150)
    ref = x / np.linalg.norm(x, axis=1, keepdims=True)  # outward: fixes the normals' signs
    w = np.random.default_rng(2).random(150)

    def dso_loss(p):
        nb, _ = jaxsimp.knn_points(p, k=10, tile=64)  # neighbourhoods follow the points
        s = jaxsimp.dso_from_points(p, nb, ref)
        return jnp.sum(w * (s.k1 + 0.5 * s.k2 + s.strength))

    def plane_loss(p):
        nb, _ = jaxsimp.knn_points(p, k=10, method="kdtree")
        nrm, _ = jaxsimp.pca_normals(p, nb)
        centre = jnp.mean(p[nb], axis=1)
        return jnp.mean(jnp.sum((p - centre) * nrm, -1) ** 2)

    with jax.enable_x64(True):
        xd = jnp.asarray(x)
        both = jax.jit(jax.value_and_grad(dso_loss))
        value, g = both(xd)
        assert np.isfinite(float(value)) and np.isfinite(np.asarray(g)).all()
        # Small steps keep every neighbourhood, so the loss is smooth there: central
        # differences of the jitted loss match the gradient.
        rng = np.random.default_rng(3)
        d = rng.normal(size=x.shape)
        h = 1e-6
        fd = (float(both(xd + h * d)[0]) - float(both(xd - h * d)[0])) / (2 * h)
        np.testing.assert_allclose(np.sum(np.asarray(g) * d), fd, rtol=1e-4)
        noisy = xd + 0.01 * jnp.asarray(rng.normal(size=x.shape))
        both = jax.jit(jax.value_and_grad(plane_loss))
        value, g = both(noisy)
        assert float(value) > 0 and np.isfinite(np.asarray(g)).all()
        # A small gradient step lowers the point-to-plane loss of the noisy cloud.
        assert float(both(noisy - 1e-3 * g / jnp.max(jnp.abs(g)))[0]) < float(value)
