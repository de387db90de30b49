"""JAX losses against hand-built answers, the host metrics, jit/vmap/grad and degenerate input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsimp

TRI = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])


def _fd_check(fn, args, *, n=2, h=1e-6, seed=0):
    """Directional central differences of a scalar fn (x64) against its gradient in all args
    (one compiled value-and-gradient serves both)."""
    both = jax.jit(jax.value_and_grad(fn, argnums=tuple(range(len(args)))))
    value, grads = both(*args)
    assert all(np.isfinite(np.asarray(g)).all() for g in grads)
    rng = np.random.default_rng(seed)
    for _ in range(n):
        dirs = [rng.normal(size=np.shape(a)) for a in args]
        plus = float(both(*[a + h * d for a, d in zip(args, dirs)])[0])
        minus = float(both(*[a - h * d for a, d in zip(args, dirs)])[0])
        exact = sum(float(np.sum(np.asarray(g) * d)) for g, d in zip(grads, dirs))
        np.testing.assert_allclose(exact, (plus - minus) / (2 * h), rtol=1e-5, atol=1e-9)
    return value


# --- KG and vertex errors ---------------------------------------------------------------


def test_animation_losses_equal_the_host_metrics():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(5, 40, 3)) + [3.0, -1, 2]
    y = x + 0.01 * rng.normal(size=x.shape)
    host = jaxsimp.vertex_errors(x, y)
    want = {
        jaxsimp.kg_loss: jaxsimp.kg_error(x, y),
        jaxsimp.vertex_rms_loss: host["rms"],
        jaxsimp.vertex_max_loss: host["max"],
    }
    with jax.enable_x64(True):
        for loss, value in want.items():
            got = _fd_check(loss, (x, y))  # differentiable in both arguments
            assert got.dtype == jnp.float64
            assert float(got) == pytest.approx(value, rel=1e-12)
    x32, y32 = x.astype(np.float32), y.astype(np.float32)
    assert jaxsimp.kg_loss(x32, y32).dtype == jnp.float32
    assert float(jaxsimp.kg_loss(x32, y32)) == pytest.approx(jaxsimp.kg_error(x, y), rel=1e-4)
    # Lossless: value 0 and a zero gradient, not the NaN of d√u/du at 0.
    for loss in want:
        value, g = jax.jit(jax.value_and_grad(loss, argnums=1))(x32, x32)
        assert float(value) == 0.0
        assert np.isfinite(np.asarray(g)).all() and not np.asarray(g).any()
    static = np.ones((3, 4, 3), np.float32)  # no spread: 0 when lossless, else inf
    assert float(jaxsimp.kg_loss(static, static)) == 0.0
    assert (
        float(jaxsimp.kg_loss(static, static + 1)) == np.inf == jaxsimp.kg_error(static, static + 1)
    )
    with pytest.raises(ValueError, match="differs from original"):
        jaxsimp.kg_loss(x32, y32[:, :10])


# --- point–triangle and point–mesh distances ------------------------------------------


def test_point_triangle_distance_in_every_region():
    cases = {  # point: squared distance to TRI (Ericson's seven regions, then on it)
        (0.2, 0.2, 1.0): 1.0,  # face
        (-1.0, -1.0, 0.0): 2.0,  # vertex a
        (2.0, 0.0, 1.0): 2.0,  # vertex b
        (-0.5, 2.0, 0.0): 1.25,  # vertex c
        (0.5, -1.0, 0.0): 1.0,  # edge ab
        (-2.0, 0.5, 0.0): 4.0,  # edge ac
        (1.0, 1.0, 0.0): 0.5,  # edge bc
        (0.0, 0.0, 0.0): 0.0,  # on vertex a
        (0.5, 0.5, 0.0): 0.0,  # on edge bc
        (0.25, 0.25, 0.0): 0.0,  # inside
    }
    p = np.array(list(cases))
    d = jaxsimp.point_triangle_distance(p, np.broadcast_to(TRI, (len(p), 3, 3)))
    np.testing.assert_allclose(d, list(cases.values()), atol=1e-7)


def test_point_triangle_distance_matches_trimesh_and_finite_differences():
    import trimesh

    rng = np.random.default_rng(1)
    tri = rng.normal(size=(200, 3, 3))
    p = 1.5 * rng.normal(size=(200, 3))
    want = np.sum((trimesh.triangles.closest_point(tri, p) - p) ** 2, axis=1)
    with jax.enable_x64(True):
        got = np.asarray(jaxsimp.point_triangle_distance(p, tri))
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)

        def total(points, triangles):
            return jnp.sum(jaxsimp.point_triangle_distance(points, triangles))

        _fd_check(total, (p, tri))


def test_point_triangle_distance_on_degenerate_triangles_has_finite_gradients():
    segment = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])  # collinear: a segment 0..2
    spot = np.zeros((3, 3))  # all three corners at the origin
    p = np.array([[0.5, 1.0, 0.0], [3.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    d = jaxsimp.point_triangle_distance(p, np.broadcast_to(segment, (4, 3, 3)))
    np.testing.assert_allclose(d, [1.0, 1.0, 0.0, 4.0], atol=1e-6)
    np.testing.assert_allclose(jaxsimp.point_triangle_distance(p, spot), np.sum(p * p, 1))

    def total(points, triangles):
        return jnp.sum(jaxsimp.point_triangle_distance(points, triangles))

    on_tri = np.array([[0.0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0], [0.2, 0.2, 0]], np.float32)
    for tris, pts in ((segment, p), (spot, p), (TRI, on_tri)):
        g = jax.grad(total, argnums=(0, 1))(
            jnp.asarray(pts, jnp.float32), jnp.asarray(tris, jnp.float32)
        )
        assert all(np.isfinite(np.asarray(a)).all() for a in g)


def _grid_mesh(n=5):
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    verts = np.c_[u.ravel(), v.ravel(), np.zeros(n * n)]
    i = np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]
    i = i.ravel()
    faces = np.concatenate([np.c_[i, i + n, i + 1], np.c_[i + 1, i + n, i + n + 1]])
    return verts, faces.astype(np.int32)


def test_point_mesh_distances_all_candidates_and_host_agree():
    import trimesh

    verts, faces = _grid_mesh(5)
    verts = verts + 0.1 * np.sin(3 * verts[:, [1, 0, 0]]) * [0, 0, 1]  # a gentle bump
    rng = np.random.default_rng(2)
    p = rng.random((60, 3)) * [1.2, 1.2, 0.6] - [0.1, 0.1, 0.3]
    want = jaxsimp.point_to_mesh_distance(p, verts, faces) ** 2
    with jax.enable_x64(True):
        all_faces = jaxsimp.point_face_distance(p, verts, faces, tile=16)
        np.testing.assert_allclose(all_faces, want, rtol=1e-9, atol=1e-12)
        pc, fc = jaxsimp.mesh_candidates(p, verts, faces, k=len(faces))
        np.testing.assert_allclose(
            jaxsimp.point_face_distance(p, verts, faces, candidates=pc), want, rtol=1e-9
        )
        # Face → point: brute force over the whole table (trimesh's closest points).
        tri = np.repeat(verts[faces], len(p), axis=0)
        pts = np.tile(p, (len(faces), 1))
        table = np.sum((trimesh.triangles.closest_point(tri, pts) - pts) ** 2, axis=1)
        fp_want = table.reshape(len(faces), len(p)).min(axis=1)
        np.testing.assert_allclose(jaxsimp.face_point_distance(p, verts, faces), fp_want)
        np.testing.assert_allclose(
            jaxsimp.face_point_distance(p, verts, faces, candidates=fc), fp_want
        )
        total = jaxsimp.point_mesh_face_distance(p, verts, faces)
        assert float(total) == pytest.approx(want.mean() + fp_want.mean(), rel=1e-12)

        def loss(points, vertices):
            return jaxsimp.point_mesh_face_distance(points, vertices, faces)

        _fd_check(loss, (p, verts))
        # Few candidates (k = 4 of 32; padded by repeats to the shape compiled above) still
        # find the nearest triangle of most points on this fine, even mesh.
        pc4, _ = jaxsimp.mesh_candidates(p, verts, faces, k=4)
        pc4 = np.pad(pc4, [(0, 0), (0, pc.shape[1] - 4)], mode="edge")
        near = jaxsimp.point_face_distance(p, verts, faces, candidates=pc4)
        assert np.mean(np.abs(np.asarray(near) - want) < 1e-9) > 0.9


def test_point_mesh_face_distance_hand_built_and_vmapped():
    clouds = np.array(
        [
            # Points → face: 1 (above the face) and 1 (beyond vertex b); face → points: 1.
            [[0.25, 0.25, 1.0], [2.0, 0.0, 0.0]],
            # Points → face: 0 (on edge bc) and 4 (beside edge ac); face → points: 0.
            [[0.5, 0.5, 0.0], [-2.0, 0.5, 0.0]],
        ],
        np.float32,
    )
    faces = np.array([[0, 1, 2]])
    batch = jax.vmap(lambda c: jaxsimp.point_mesh_face_distance(c, TRI, faces))(clouds)
    np.testing.assert_allclose(batch, [1.0 + 1.0, 2.0 + 0.0], rtol=1e-6)
    loop = [jaxsimp.point_mesh_face_distance(c, TRI, faces) for c in clouds]
    np.testing.assert_allclose(batch, loop, rtol=1e-6)


# --- chamfer ------------------------------------------------------------------------------


def _chamfer_reference(x, y):
    d = np.sum((x[:, None] - y[None]) ** 2, -1)
    return d.min(1), d.min(0)


def test_chamfer_hand_built_and_reductions():
    x = np.array([[0.0, 0, 0], [1, 0, 0]], np.float32)
    y = np.array([[0.0, 0, 1]], np.float32)
    # x → y: 1 and 2; y → x: 1.
    assert float(jaxsimp.chamfer_distance(x, y)) == pytest.approx(1.5 + 1.0)
    assert float(jaxsimp.chamfer_distance(x, y, point_reduction="sum")) == pytest.approx(4.0)
    assert float(jaxsimp.chamfer_distance(x, y, point_reduction="max")) == pytest.approx(3.0)
    assert float(jaxsimp.chamfer_distance(x, y, single_directional=True)) == pytest.approx(1.5)
    dx, dy = jaxsimp.chamfer_distance(x, y, point_reduction=None)
    np.testing.assert_allclose(dx, [1.0, 2.0])
    np.testing.assert_allclose(dy, [1.0])
    with pytest.raises(ValueError, match="point_reduction"):
        jaxsimp.chamfer_distance(x, y, point_reduction="median")
    with pytest.raises(ValueError, match="batch_reduction"):
        jaxsimp.chamfer_distance(x, y, batch_reduction="max")


def test_chamfer_tiles_masks_batches_and_weights():
    rng = np.random.default_rng(4)
    x = rng.random((2, 150, 3)).astype(np.float32)
    y = rng.random((2, 97, 3)).astype(np.float32)
    nx, ny = [150, 90], [97, 60]
    x_mask = np.arange(150)[None] < np.array(nx)[:, None]
    y_mask = np.arange(97)[None] < np.array(ny)[:, None]
    x[1, 90:] = 50.0  # padding far away: it must be neither matched nor queried
    y[1, 60:] = -50.0
    per = []
    for b in range(2):
        rx, ry = _chamfer_reference(x[b, : nx[b]], y[b, : ny[b]])
        per.append(rx.mean() + ry.mean())
    # Several tiles with a remainder, one tile, and the host k-d tree through the callback.
    for tile, method in ((32, "tiled"), (2048, "tiled"), (32, "kdtree")):
        got = jaxsimp.chamfer_distance(
            x, y, x_mask=x_mask, y_mask=y_mask, batch_reduction=None, tile=tile, method=method
        )
        np.testing.assert_allclose(got, per, rtol=1e-5)
    mean = jaxsimp.chamfer_distance(x, y, x_mask=x_mask, y_mask=y_mask, tile=32)
    assert float(mean) == pytest.approx(np.mean(per), rel=1e-5)
    w = np.array([1.0, 3.0], np.float32)
    weighted = jaxsimp.chamfer_distance(x, y, x_mask=x_mask, y_mask=y_mask, weights=w, tile=32)
    assert float(weighted) == pytest.approx(np.dot(w, per) / 4.0, rel=1e-5)
    # vmap over the batch equals the batched call; jit equals eager (no jit).
    vm = jax.vmap(
        lambda a, b, ma, mb: jaxsimp.chamfer_distance(a, b, x_mask=ma, y_mask=mb, tile=32)
    )(x, y, x_mask, y_mask)
    np.testing.assert_allclose(vm, per, rtol=1e-5)
    # jit of the whole call (reductions included) equals the call.
    whole = jax.jit(
        lambda a, b: jaxsimp.chamfer_distance(a, b, x_mask=x_mask, y_mask=y_mask, tile=32)
    )
    assert float(whole(x, y)) == pytest.approx(float(mean), rel=1e-6)


def test_chamfer_gradients_match_finite_differences_and_are_finite_on_duplicates():
    rng = np.random.default_rng(5)
    with jax.enable_x64(True):
        x, y = rng.random((30, 3)), rng.random((25, 3))
        loss = jax.jit(lambda a, b: jaxsimp.chamfer_distance(a, b, tile=8))
        assert loss(x, y).dtype == jnp.float64
        _fd_check(loss, (x, y))
        # Gradient of the mean x → y direction, by hand: 2 (x_i − y_nn(i)) / N.
        dx, _ = _chamfer_reference(x, y)
        g = np.asarray(
            jax.grad(lambda a: jaxsimp.chamfer_distance(a, y, single_directional=True))(x)
        )
        nn = np.argmin(np.sum((x[:, None] - y[None]) ** 2, -1), 1)
        np.testing.assert_allclose(g, 2 * (x - y[nn]) / 30, rtol=1e-10)
        g_kd = jax.grad(
            lambda a: jaxsimp.chamfer_distance(a, y, single_directional=True, method="kdtree")
        )(x)
        np.testing.assert_allclose(g_kd, g, rtol=1e-12)
    dup = rng.random((20, 3)).astype(np.float32)
    dup[5] = dup[3]
    g = jax.grad(lambda a, b: jaxsimp.chamfer_distance(a, b), argnums=(0, 1))(dup, dup.copy())
    assert all(np.isfinite(np.asarray(a)).all() and not np.asarray(a).any() for a in g)


# --- surface sampling ---------------------------------------------------------------------


def test_sample_mesh_points_is_area_weighted_on_the_surface_and_differentiable():
    verts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0], [3, 0, 0], [0, 0, 2]])
    verts[3:] += [0, 5, 0]  # a second triangle, of area 3 (the first: 0.5)
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    n = 4000
    u = np.random.default_rng(6).random((n, 3)).astype(np.float32)
    pts, nrm = jaxsimp.sample_mesh_points(verts, faces, uniforms=u, return_normals=True)
    on_second = np.asarray(pts)[:, 1] > 2.5
    assert abs(on_second.mean() - 3.0 / 3.5) < 0.02
    tri = verts[faces][on_second.astype(int)]
    np.testing.assert_allclose(jaxsimp.point_triangle_distance(pts, tri), 0, atol=1e-10)
    np.testing.assert_allclose(nrm[~on_second], [[0, 0, 1]] * int((~on_second).sum()))
    # (u1, u2) = (0, ·) is corner a; (1, 0) corner b; (1, 1) corner c.
    corners = np.array([[0.1, 0.0, 0.5], [0.1, 1.0, 0.0], [0.1, 1.0, 1.0]], np.float32)
    np.testing.assert_allclose(
        jaxsimp.sample_mesh_points(verts, faces, uniforms=corners), verts[:3]
    )
    # Uniform over each triangle: the mean of many samples is the centroid.
    first = np.asarray(pts)[~on_second]
    np.testing.assert_allclose(first.mean(0), [1 / 3, 1 / 3, 0], atol=0.02)
    with jax.enable_x64(True):
        u64 = u[:50].astype(np.float64)
        c = np.random.default_rng(7).normal(size=(50, 3))

        def loss(v):
            return jnp.sum(jaxsimp.sample_mesh_points(v, faces, uniforms=u64) * c)

        _fd_check(loss, (verts.astype(np.float64),))


# --- regularisers -------------------------------------------------------------------------


def _tetrahedron(side=2.0):
    v = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) * side / np.sqrt(8)
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]], np.int32)
    return v, f


def _dense_laplacian_loss(v, f, method):
    """PyTorch3D's definitions written densely in NumPy (the reference)."""
    n = len(v)
    if method == "uniform":
        adj = np.zeros((n, n))
        for a, b in ((0, 1), (1, 2), (2, 0)):
            adj[f[:, a], f[:, b]] = adj[f[:, b], f[:, a]] = 1
        deg = adj.sum(1)
        inv = np.where(deg > 0, 1 / np.where(deg > 0, deg, 1), 0)
        delta = inv[:, None] * (adj @ v) - v
    else:
        t = v[f]
        a = np.linalg.norm(t[:, 1] - t[:, 2], axis=1)
        b = np.linalg.norm(t[:, 0] - t[:, 2], axis=1)
        c = np.linalg.norm(t[:, 0] - t[:, 1], axis=1)
        s = (a + b + c) / 2
        area = np.sqrt(np.maximum(s * (s - a) * (s - b) * (s - c), 1e-12))
        cot = np.stack([b * b + c * c - a * a, a * a + c * c - b * b, a * a + b * b - c * c], 1)
        cot = cot / area[:, None] / 4
        lap = np.zeros((n, n))
        for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
            np.add.at(lap, (f[:, i], f[:, j]), cot[:, k])
            np.add.at(lap, (f[:, j], f[:, i]), cot[:, k])
        row = lap.sum(1)
        if method == "cot":
            delta = (lap @ v) / row[:, None] - v
        else:
            va = np.zeros(n)
            np.add.at(va, f.ravel(), np.repeat(area, 3))
            delta = (lap @ v - row[:, None] * v) * (0.25 / va)[:, None]
    return np.linalg.norm(delta, axis=1).mean()


def test_regularisers_on_hand_built_meshes():
    v, f = _tetrahedron(side=2.0)
    assert float(jaxsimp.mesh_edge_loss(v, f)) == pytest.approx(4.0)
    assert float(jaxsimp.mesh_edge_loss(v, f, target_length=2.0)) == pytest.approx(0.0, abs=1e-6)
    assert float(jaxsimp.mesh_edge_loss(v, f, target_length=1.0)) == pytest.approx(1.0)
    # Each vertex's neighbours are the other three: δ = −4v/3, ‖δ‖ = 4R/3 with R = √(3/8)·side.
    lap = jaxsimp.mesh_laplacian_smoothing(v, f)
    assert float(lap) == pytest.approx(4 / 3 * np.sqrt(3 / 8) * 2.0, rel=1e-6)
    # Any two faces of a regular tetrahedron meet at arccos(1/3); PyTorch3D's normals of the
    # two sides then make cos = −1/3.
    assert float(jaxsimp.mesh_normal_consistency(v, f)) == pytest.approx(4 / 3, rel=1e-6)
    verts, faces = _grid_mesh(5)
    assert float(jaxsimp.mesh_normal_consistency(verts, faces)) == pytest.approx(0.0, abs=1e-7)
    flipped = faces.copy()
    flipped[::3] = flipped[::3, ::-1]  # winding does not matter to PyTorch3D's definition
    assert float(jaxsimp.mesh_normal_consistency(verts, flipped)) == pytest.approx(0.0, abs=1e-7)
    # A sheet folded by 90° along x = 0.5 (an edge of the grid): the fold's pairs are 1 − 0.
    folded = verts.copy()
    right = folded[:, 0] > 0.5
    folded[right, 2] = folded[right, 0] - 0.5
    folded[right, 0] = 0.5
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), 1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    n_pairs = int((counts == 2).sum())
    fold_pairs = 4  # the four grid edges on the fold line
    want = fold_pairs / n_pairs
    assert float(jaxsimp.mesh_normal_consistency(folded, faces)) == pytest.approx(want, rel=1e-6)
    rng = np.random.default_rng(8)
    bumpy = verts + 0.05 * rng.normal(size=verts.shape)
    for method in ("uniform", "cot", "cotcurv"):
        got = jaxsimp.mesh_laplacian_smoothing(bumpy, faces, method=method)
        assert float(got) == pytest.approx(_dense_laplacian_loss(bumpy, faces, method), rel=1e-5)
    with pytest.raises(ValueError, match="method"):
        jaxsimp.mesh_laplacian_smoothing(v, f, method="mean")


def test_regulariser_gradients_are_finite_differences_and_finite_on_flat_and_degenerate():
    verts, faces = _grid_mesh(4)
    bumpy = verts + 0.05 * np.random.default_rng(9).normal(size=verts.shape)
    with jax.enable_x64(True):
        for fn in (
            lambda v: jaxsimp.mesh_edge_loss(v, faces, target_length=0.3),
            lambda v: jaxsimp.mesh_laplacian_smoothing(v, faces),
            lambda v: jaxsimp.mesh_normal_consistency(v, faces),
        ):
            _fd_check(fn, (bumpy,))
    # (The cotangent weights are constants under differentiation, as in PyTorch3D, so the
    # "cot" gradient is not the derivative of the loss: finite-checked below only.)
    # A flat grid (the uniform Laplacian's δ is 0 inside: ‖·‖ at 0), a collapsed edge, a
    # triangle of zero area: gradients finite.
    flat = verts.astype(np.float32)
    degenerate = flat.copy()
    degenerate[1] = degenerate[0]
    for v in (flat, degenerate):
        for fn in (
            lambda v: jaxsimp.mesh_edge_loss(v, faces, target_length=0.3),
            lambda v: jaxsimp.mesh_laplacian_smoothing(v, faces),
            lambda v: jaxsimp.mesh_laplacian_smoothing(v, faces, method="cotcurv"),
            lambda v: jaxsimp.mesh_normal_consistency(v, faces),
        ):
            assert np.isfinite(np.asarray(jax.grad(fn)(v))).all()
    batch = np.stack([bumpy, verts]).astype(np.float32)
    vm = jax.vmap(lambda v: jaxsimp.mesh_normal_consistency(v, faces))(batch)
    np.testing.assert_allclose(
        vm, [jaxsimp.mesh_normal_consistency(b, faces) for b in batch], rtol=1e-6
    )
