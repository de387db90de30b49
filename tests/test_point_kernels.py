"""Neighbourhoods, closed-form eigh, normals, orientation and the DSO against exact answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsimp


def _fibonacci_sphere(n, r=1.0):
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    return r * np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


def test_knn_matches_brute_force_and_skips_self():
    x = np.random.default_rng(0).random((200, 3))
    x[7] = x[3]  # a duplicate: its twin is a neighbour at distance 0, itself is not
    idx, dist = jaxsimp.knn(x, k=5)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    np.fill_diagonal(d, np.inf)
    np.testing.assert_allclose(dist, np.sort(d, axis=1)[:, :5], atol=1e-12)
    assert not (idx == np.arange(200)[:, None]).any()
    assert idx[3, 0] == 7 and idx[7, 0] == 3
    plain, none = jaxsimp.knn(x, k=5, distances=False)
    np.testing.assert_array_equal(plain, idx)
    assert none is None
    # Without duplicates every query returns the point itself first (the fast path).
    y = np.random.default_rng(1).random((200, 3))
    iy, dy = jaxsimp.knn(y, k=5)
    e = np.linalg.norm(y[:, None] - y[None], axis=2)
    np.fill_diagonal(e, np.inf)
    np.testing.assert_array_equal(iy, np.argsort(e, axis=1)[:, :5])
    np.testing.assert_allclose(dy, np.sort(e, axis=1)[:, :5], atol=1e-12)
    with pytest.raises(ValueError, match="k must be in"):
        jaxsimp.knn(x, k=200)


def test_adaptive_radius_is_scaled_fourth_distance():
    x = np.random.default_rng(1).random((50, 3))
    d = np.sort(np.linalg.norm(x[:, None] - x[None], axis=2), axis=1)[:, 4]  # column 0 is self
    np.testing.assert_allclose(jaxsimp.adaptive_radius(x, scale=1.5), 1.5 * d)
    idx, valid = jaxsimp.ball_neighbours(x, jaxsimp.adaptive_radius(x, scale=1.0), k_max=8)
    assert valid.sum(axis=1).min() >= 4 and idx.shape == (50, 8)


def test_grid_cells_hand_built():
    x = np.array([[0.0, 0, 0], [0.4, 0.1, 0], [1.2, 0, 0], [0.1, 0.1, 2.5]])
    ids, coords = jaxsimp.grid_cells(x, cell_size=0.5)
    np.testing.assert_array_equal(coords, [[0, 0, 0], [0, 0, 0], [2, 0, 0], [0, 0, 5]])
    assert ids[0] == ids[1] and len(set(ids.tolist())) == 3


def test_eigh3_matches_lapack_and_handles_degenerate_input():
    rng = np.random.default_rng(2)
    a = rng.normal(size=(500, 3, 3))
    a = (a @ a.transpose(0, 2, 1)).astype(np.float32)
    lam, vec = jaxsimp.internal.eigh3_smallest(a)
    ref_lam, ref_vec = np.linalg.eigh(a.astype(np.float64))
    np.testing.assert_allclose(lam, ref_lam, atol=2e-4 * np.abs(ref_lam).max())
    gap = (ref_lam[:, 1] - ref_lam[:, 0]) / ref_lam[:, 2]
    ok = gap > 1e-2
    np.testing.assert_allclose(
        np.abs(np.sum(np.asarray(vec)[ok] * ref_vec[ok, :, 0], 1)), 1.0, atol=1e-3
    )
    flat = np.diag([1.0, 2.0, 0.0]).astype(np.float32)[None]
    np.testing.assert_allclose(
        np.abs(jaxsimp.internal.eigh3_smallest(flat)[1][0]), [0, 0, 1], atol=1e-6
    )
    line = np.diag([0.0, 0.0, 3.0]).astype(np.float32)[None]  # λ0 = λ1: any unit vector ⟂ z
    v = np.asarray(jaxsimp.internal.eigh3_smallest(line)[1][0])
    assert abs(np.linalg.norm(v) - 1) < 1e-6 and abs(v[2]) < 1e-6
    assert np.isfinite(
        np.asarray(jaxsimp.internal.eigh3_smallest(np.zeros((1, 3, 3), np.float32))[1])
    ).all()


def test_normals_on_plane_and_orientation_on_spheres():
    rng = np.random.default_rng(3)
    plane = np.c_[rng.random((300, 2)), np.zeros(300)]
    nrm, sigma, _ = jaxsimp.estimate_normals(plane, k=10)
    np.testing.assert_allclose(nrm, np.tile([0, 0, 1.0], (300, 1)), atol=1e-5)  # oriented +z
    assert sigma.max() < 1e-6
    # Two separate spheres: every component is oriented on its own, outward at its top.
    s = _fibonacci_sphere(800)
    x = np.r_[s, s + [5.0, 0, 0]]
    nrm, sigma, nb = jaxsimp.estimate_normals(x, k=12)
    centre = np.r_[np.zeros((800, 3)), np.tile([5.0, 0, 0], (800, 1))]
    assert (np.sum(nrm * (x - centre), 1) > 0.99).all()
    _, vec = jaxsimp.internal.covariance_eigh(x, nb)  # LAPACK reference for the closed form
    np.testing.assert_allclose(np.abs(np.sum(np.asarray(vec)[:, :, 0] * nrm, 1)), 1.0, atol=1e-4)
    assert 0 < sigma.max() < 0.01


def test_dso_sphere_plane_cylinder_exact_with_exact_normals():
    r = 0.5
    x = _fibonacci_sphere(1000, r)
    nb, _ = jaxsimp.knn(x, k=10)
    so = jaxsimp.shape_operator(x, x / r, nb)
    np.testing.assert_allclose(so.k1, 1 / r, rtol=1e-4)
    np.testing.assert_allclose(so.k2, 1 / r, rtol=1e-4)
    np.testing.assert_allclose(so.strength, np.sqrt(2) / r, rtol=1e-4)
    rng = np.random.default_rng(4)
    plane = np.c_[rng.random((1000, 2)), np.zeros(1000)]
    nb, _ = jaxsimp.knn(plane, k=10)
    so = jaxsimp.shape_operator(plane, np.tile([0, 0, 1.0], (1000, 1)), nb)
    assert np.abs(np.asarray(so.S)).max() < 1e-6
    th, z = rng.uniform(0, 2 * np.pi, 1000), rng.uniform(-1, 1, 1000)
    cyl = np.c_[r * np.cos(th), r * np.sin(th), z]
    nb, _ = jaxsimp.knn(cyl, k=10)
    so = jaxsimp.shape_operator(cyl, np.c_[np.cos(th), np.sin(th), np.zeros(1000)], nb)
    np.testing.assert_allclose(so.k1, 1 / r, rtol=1e-3)
    np.testing.assert_allclose(so.k2, 0.0, atol=1e-3)
    # Estimated (PCA + MST) normals: same answers within the discretisation error.
    nrm, _, nb = jaxsimp.estimate_normals(x, k=10)
    so = jaxsimp.shape_operator(x, nrm, nb)
    np.testing.assert_allclose(np.median(np.asarray(so.k1 + so.k2)) / 2, 1 / r, rtol=0.03)


def test_dso_is_per_point_and_differentiable_in_positions():
    x = _fibonacci_sphere(120, 1.0) * [1.0, 0.8, 0.6]  # an ellipsoid: distinct curvatures
    nrm, _, nb = jaxsimp.estimate_normals(x, k=10)
    so = jaxsimp.shape_operator(x, nrm, nb)
    perm = np.random.default_rng(5).permutation(120)
    inv = np.argsort(perm)
    so_p = jaxsimp.shape_operator(x[perm], nrm[perm], inv[nb[perm]].astype(np.int32))
    np.testing.assert_allclose(so_p.k1, np.asarray(so.k1)[perm], rtol=1e-4, atol=1e-5)
    with jax.enable_x64(True):
        xd = jnp.asarray(x, jnp.float64)
        ref = jnp.asarray(nrm, jnp.float64)
        w = jnp.asarray(np.random.default_rng(6).random(120))

        def loss(p):
            s = jaxsimp.dso_from_points(p, nb, ref)
            return jnp.sum(w * (s.k1 + 0.5 * s.k2 + s.strength))

        loss = jax.jit(loss)
        g = np.asarray(jax.jit(jax.grad(loss))(xd))
        assert np.isfinite(g).all()
        rng = np.random.default_rng(7)
        for _ in range(3):
            d = rng.normal(size=x.shape)
            h = 1e-6
            fd = (float(loss(xd + h * d)) - float(loss(xd - h * d))) / (2 * h)
            np.testing.assert_allclose(np.sum(g * d), fd, rtol=1e-4)


def test_blocked_kernels_match_one_block(monkeypatch):
    import jaxsimp._padding as padding

    x = np.random.default_rng(8).random((2500, 3)) * [1, 1, 0.1]
    nrm, sigma, nb = jaxsimp.estimate_normals(x, k=8, orient=False)
    monkeypatch.setattr(padding, "CHUNK", 1024)  # three blocks, the last one padded
    nrm_b, sigma_b, nb_b = jaxsimp.estimate_normals(x, k=8, orient=False)
    np.testing.assert_array_equal(nb, nb_b)
    # Another block size is another compiled shape: float32 rounding differs a little on
    # near-degenerate neighbourhoods, a wrong row would differ by O(1).
    assert np.abs(np.sum(nrm_b * nrm, axis=1)).min() > 1 - 1e-4
    np.testing.assert_allclose(sigma_b, sigma, atol=1e-5)


def test_unique_keys_and_row_keys_match_numpy():
    from jaxsimp._keys import row_keys, unique_keys

    rng = np.random.default_rng(3)
    keys = rng.integers(0, 50, 1000)
    np.testing.assert_array_equal(unique_keys(keys), np.unique(keys))
    for got, want in zip(
        unique_keys(keys, return_inverse=True, return_counts=True),
        np.unique(keys, return_inverse=True, return_counts=True),
    ):
        np.testing.assert_array_equal(got, want)
    assert unique_keys(np.zeros(0, np.int64)).size == 0
    rows = rng.integers(0, 7, (200, 3))
    k = row_keys(rows, 7)
    np.testing.assert_array_equal(k, (rows[:, 0] * 7 + rows[:, 1]) * 7 + rows[:, 2])
    assert np.array_equal(np.argsort(k, kind="stable"), np.lexsort(rows.T[::-1]))
    assert row_keys(rows, 3_000_000) is None  # 3e6³ overflows int64
