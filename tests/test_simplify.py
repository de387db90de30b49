"""simplify(), pair contraction, metro errors, point files and the CLI."""

import json

import numpy as np
import pytest
import trimesh

import jaxsimp
from jaxsimp._cli import main


def _sphere(n=2000, seed=0):
    p = np.random.default_rng(seed).normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def _cube_surface(n=2500, seed=1):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3))
    axis = rng.integers(0, 3, n)
    p[np.arange(n), axis] = np.sign(rng.uniform(-1, 1, n))
    return p


@pytest.mark.parametrize(
    "points, message",
    [
        (np.zeros((0, 3)), "empty"),
        (
            np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan], [1, 1, 1]]),
            r"1 point is not finite \(point 3: 0 0 nan\)",
        ),
        (np.eye(3), "N = 3"),
        (np.c_[np.linspace(0, 1, 50), 2 * np.linspace(0, 1, 50), np.zeros(50)], "collinear"),
        (np.ones((10, 3)), "coincide"),
    ],
)
def test_bad_clouds_are_refused(points, message):
    with pytest.raises(jaxsimp.PointCloudError, match=message):
        jaxsimp.simplify(points, target=3)


def test_misuse_names_the_value():
    x = _sphere(100)
    with pytest.raises(ValueError, match=r"target must be in \[1, N=100\], got 101"):
        jaxsimp.simplify(x, target=101)
    with pytest.raises(ValueError, match="at most one of flatness, target, ratio"):
        jaxsimp.simplify(x, flatness=0.01, target=10)
    with pytest.raises(ValueError, match="ratio must be in"):
        jaxsimp.simplify(x, method="dso", ratio=1.5)
    with pytest.raises(ValueError, match="method must be one of"):
        jaxsimp.simplify(x, method="qem")
    with pytest.raises(ValueError, match="shape"):
        jaxsimp.simplify(np.zeros((10, 2)))
    with pytest.raises(TypeError, match="target"):
        jaxsimp.simplify(x, target=10.5)


def test_octree_and_dso_results_are_consistent_input_subsets():
    x = _sphere(1000)
    octree, dso = jaxsimp.simplify(x, target=100), jaxsimp.simplify(x, method="dso", target=100)
    for res in (octree, dso):
        assert np.unique(res.indices).size == res.indices.size
        np.testing.assert_array_equal(res.points, x.astype(np.float32)[res.indices])
        np.testing.assert_allclose(np.linalg.norm(res.normals, axis=1), 1.0, atol=1e-5)
        assert (np.sum(res.normals * res.points, 1) > 0.9).all()  # outward, consistently
        assert (
            abs(np.median(res.k1 + res.k2) / 2 - 1.0) < 0.05 and res.k2.min() > 0.3
        )  # unit sphere
    assert dso.indices.size == 100 and dso.cells is None and not dso.dummy.any()
    assert 50 <= octree.indices.size <= 200 and octree.cells is not None
    again = jaxsimp.simplify(x, flatness=octree.flatness, min_depth=octree.min_depth)
    np.testing.assert_array_equal(again.indices, octree.indices)
    assert octree.flatness is not None and octree.cells.leaf.sum() == (~octree.dummy).sum()


def test_coplanar_input_is_handled():
    rng = np.random.default_rng(2)
    plane = np.c_[rng.random((800, 2)), np.zeros(800)]
    res = jaxsimp.simplify(plane, method="dso", ratio=0.1)
    assert res.indices.size == 80
    # Even spread on a plane (the plane term is 0; the distance term decides).
    d, _ = jaxsimp.knn(res.points, k=1)[1], None
    assert d.max() < 4 * np.median(d)
    assert jaxsimp.simplify(plane, flatness=0.01).indices.size >= 16


def test_input_order_does_not_change_the_kept_points():
    x = _sphere(1200, seed=4)
    perm = np.random.default_rng(5).permutation(len(x))
    for method in ("octree", "dso"):
        a = jaxsimp.simplify(x, method=method, target=150)
        b = jaxsimp.simplify(x[perm], method=method, target=150)
        np.testing.assert_array_equal(np.sort(perm[b.indices]), np.sort(a.indices))
        np.testing.assert_array_equal(b.input_normals[np.argsort(perm)], a.input_normals)
    assert np.all(np.diff(b.indices) > 0)  # dso: ascending, as documented


def test_stray_points_are_dropped_before_either_method():
    x = _sphere(1500)
    strays = np.array([[30.0, 0.0, 0.0], [0.0, -25.0, 4.0]])
    cloud = np.r_[x[:700], strays[:1], x[700:], strays[1:]]
    at = np.array([700, 1501])
    far = jaxsimp.isolated_points(cloud, jaxsimp.knn(cloud, k=16, distances=False)[0])
    np.testing.assert_array_equal(np.flatnonzero(far), at)
    for method in ("octree", "dso"):
        res = jaxsimp.simplify(cloud, method=method, target=150)
        np.testing.assert_array_equal(res.isolated, at)
        assert not np.isin(at, res.indices).any() and res.input_count == 1502
        assert res.input_normals.shape == (1502, 3)
        np.testing.assert_array_equal(res.points, cloud.astype(np.float32)[res.indices])
        if res.cells is not None:
            # The octree's cells name input points of the whole cloud, not of the rest.
            np.testing.assert_array_equal(
                res.cells.relevant[res.cells.leaf], res.indices[~res.dummy]
            )
        kept_all = jaxsimp.simplify(cloud, method=method, target=150, isolation=None)
        assert kept_all.isolated.size == 0 and np.isin(at, kept_all.indices).all()
    with pytest.raises(ValueError, match="isolation must be > 1 or None, got 0.5"):
        jaxsimp.simplify(cloud, isolation=0.5)
    with pytest.raises(ValueError, match="factor must be > 1, got 1.0"):
        jaxsimp.isolated_points(cloud, np.zeros((1502, 1), np.int64), factor=1.0)


def test_max_cost_is_reported_in_the_unit_it_is_given_in():
    # A fraction of the squared bounding-box diagonal, both ways: the same for any scale.
    x = _sphere(1500)
    small = jaxsimp.simplify(x, method="dso", max_cost=1e-4)
    large = jaxsimp.simplify(100.0 * x, method="dso", max_cost=1e-4)
    assert 0 < small.max_cost <= 1e-4 and 0 < large.max_cost <= 1e-4
    np.testing.assert_allclose(large.max_cost, small.max_cost, rtol=1e-3)


def test_contraction_postpones_features():
    x = _cube_surface()
    nrm, _, nb = jaxsimp.estimate_normals(x, k=16)
    so = jaxsimp.shape_operator(x, nrm, nb)
    strength = np.asarray(so.strength)
    near_edge = lambda p: np.sort(np.abs(p), axis=1)[:, 1] > 0.9  # noqa: E731
    plain = jaxsimp.internal.contract(
        x, nrm, strength, target=250, feature_weight=0.0, uniformity=0.05
    )
    aware = jaxsimp.internal.contract(
        x, nrm, strength, target=250, feature_weight=10.0, uniformity=0.05
    )
    assert plain.indices.size == aware.indices.size == 250
    # 19 % of the cube's area is in the edge band; with a weak reach term the plane quadrics
    # alone keep edges, and postponing feature points keeps more.
    assert near_edge(x).mean() < 0.21
    assert (
        near_edge(x[aware.indices]).mean()
        >= near_edge(x[plain.indices]).mean()
        > 2 * near_edge(x).mean()
    )
    # The default reach weight evens the density out, and feature points still win.
    plain = jaxsimp.internal.contract(x, nrm, strength, target=250, feature_weight=0.0)
    aware = jaxsimp.internal.contract(x, nrm, strength, target=250, feature_weight=10.0)
    assert (
        near_edge(x[aware.indices]).mean()
        > near_edge(x[plain.indices]).mean()
        > 1.5 * near_edge(x).mean()
    )
    # Cost threshold alone: a smaller threshold keeps more, and no accepted cost exceeds it.
    loose = jaxsimp.internal.contract(x, nrm, strength, max_cost=1e-4)
    tight = jaxsimp.internal.contract(x, nrm, strength, max_cost=1e-6)
    assert tight.indices.size > loose.indices.size
    assert 0 < tight.max_cost <= 1e-6


def test_contraction_takes_the_normals_neighbours():
    # simplify hands contract the normals' 16-NN: its first 8 columns are the search's result.
    x = _cube_surface()
    nrm, _, nb = jaxsimp.estimate_normals(x, k=16)
    strength = np.asarray(jaxsimp.shape_operator(x, nrm, nb).strength)
    searched = jaxsimp.internal.contract(x, nrm, strength, target=300)
    given = jaxsimp.internal.contract(x, nrm, strength, target=300, neighbours=nb)
    np.testing.assert_array_equal(given.indices, searched.indices)
    assert given.rounds == searched.rounds
    # ... and they are the ones used: other partners, another result.
    farther = jaxsimp.internal.contract(x, nrm, strength, target=300, neighbours=nb[:, 8:])
    assert not np.array_equal(farther.indices, searched.indices)
    with pytest.raises(
        ValueError, match=r"neighbours must be \[N=2500, K >= 8\], got shape \(2500, 4\)"
    ):
        jaxsimp.internal.contract(x, nrm, strength, target=300, neighbours=nb[:, :4])


def test_point_to_mesh_distance_is_exact():
    mesh = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    q = np.random.default_rng(3).normal(size=(300, 3)) * 1.2
    tri = v[f]
    brute = np.array([min(_point_triangle(p, *t) for t in tri) for p in q[:100]])
    got = jaxsimp.point_to_mesh_distance(q, v, f)
    np.testing.assert_allclose(got[:100], brute, atol=1e-12)


def _point_triangle(p, a, b, c):
    # Brute-force reference: the plane projection if inside, else the nearest edge point.
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    proj = p - np.dot(p - a, n) * n
    bary = np.linalg.solve(np.c_[b - a, c - a, n], proj - a)[:2]
    if bary.min() >= 0 and bary.sum() <= 1:
        return abs(np.dot(p - a, n))
    best = np.inf
    for u, v in ((a, b), (b, c), (c, a)):
        t = np.clip(np.dot(p - u, v - u) / np.dot(v - u, v - u), 0, 1)
        best = min(best, np.linalg.norm(p - (u + t * (v - u))))
    return best


def test_point_set_and_mesh_error_on_hand_built_cases():
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    f = np.array([[0, 1, 2], [0, 2, 3]])
    diag = np.sqrt(2.0)
    pts = np.array([[0.5, 0.5, 0.1], [0.2, 0.7, -0.1]])
    err = jaxsimp.point_set_error(pts, v, f, samples=5000)
    assert err["offset_rms"] == pytest.approx(0.1 / diag) and err["offset_max"] == pytest.approx(
        0.1 / diag
    )
    # Coverage of two points over the unit square: the farthest sample is near a corner.
    assert 0.5 / diag < err["coverage_max"] < np.sqrt(0.5**2 + 0.5**2 + 0.1**2) / diag + 1e-9
    assert err["hausdorff"] == max(err["offset_max"], err["coverage_max"])
    same = jaxsimp.mesh_error(v, f, v, f, samples=2000)
    assert same["hausdorff"] < 1e-12
    lifted = jaxsimp.mesh_error(v + [0, 0, 0.05], f, v, f, samples=2000)
    assert lifted["rms"] == pytest.approx(0.05 / diag) and lifted["hausdorff"] == pytest.approx(
        0.05 / diag
    )


@pytest.mark.parametrize("ext", [".ply", ".obj", ".xyz", ".npz"])
def test_point_files_round_trip(tmp_path, ext):
    x = np.random.default_rng(4).random((20, 3)).astype(np.float32)
    n = x / np.linalg.norm(x, axis=1, keepdims=True)
    faces = None if ext == ".xyz" else np.array([[0, 1, 2], [3, 4, 5]], np.int32)
    jaxsimp.write_points(tmp_path / f"a{ext}", x, normals=n, faces=faces)
    d = jaxsimp.read_points(tmp_path / f"a{ext}")
    np.testing.assert_array_equal(d.points, x)
    np.testing.assert_array_equal(d.normals, n)
    if faces is not None:
        np.testing.assert_array_equal(d.faces, faces)  # unreferenced points are kept


def test_bad_point_files(tmp_path):
    with pytest.raises(jaxsimp.PointFileError, match="no such file"):
        jaxsimp.read_points(tmp_path / "missing.ply")
    with pytest.raises(ValueError, match="unsupported point file extension"):
        jaxsimp.read_points(tmp_path / "a.stl")
    np.savez(tmp_path / "b.npz", vertices=np.zeros((3, 3)))
    with pytest.raises(jaxsimp.PointFileError, match="no 'points' array"):
        jaxsimp.read_points(tmp_path / "b.npz")
    (tmp_path / "c.xyz").write_text("1 2 3 4\n5 6 7 8\n")
    with pytest.raises(jaxsimp.PointFileError, match="4 columns"):
        jaxsimp.read_points(tmp_path / "c.xyz")
    (tmp_path / "d.ply").write_bytes(b"ply\nformat nonsense\n")
    with pytest.raises(jaxsimp.PointFileError, match="d.ply: not a valid PLY file: no end_header"):
        jaxsimp.read_points(tmp_path / "d.ply")
    with pytest.raises(ValueError, match="XYZ files cannot hold faces"):
        jaxsimp.write_points(tmp_path / "e.xyz", np.zeros((3, 3)), faces=np.zeros((1, 3), int))


def test_cli_simplify_report_and_exit_codes(tmp_path, capsys):
    mesh = trimesh.creation.icosphere(subdivisions=3)
    src = tmp_path / "s.npz"
    np.savez(src, points=mesh.vertices.astype(np.float32), faces=mesh.faces.astype(np.int32))
    out, report = tmp_path / "o.ply", tmp_path / "r.json"
    assert (
        main(
            [
                "simplify",
                str(src),
                "-o",
                str(out),
                "--method",
                "dso",
                "--ratio",
                "0.25",
                "--report",
                str(report),
                "--quiet",
            ]
        )
        == 0
    )
    rep = json.loads(report.read_text())
    assert rep["output_points"] == round(0.25 * 642) == jaxsimp.read_points(out).points.shape[0]
    assert rep["isolated_points"] == 0
    assert (
        0 < rep["error"]["coverage_rms"] < rep["error"]["hausdorff"] < 0.2
        and rep["error"]["offset_max"] < 1e-6
    )
    bad = tmp_path / "nan.xyz"
    bad.write_text("0 0 0\n1 0 0\nnan 1 0\n0 0 1\n1 1 1\n")
    capsys.readouterr()
    assert main(["simplify", str(bad), "-o", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert f"{bad}: 1 point is not finite (point 2: nan 1 0)" in err and err.count("\n") == 1
    with pytest.raises(SystemExit) as usage:
        main(["simplify", str(src), "-o", str(out), "--flatness", "0.01", "--target", "5"])
    assert usage.value.code == 2
    assert main(["simplify", str(src), "-o", str(out), "--method", "dso"]) == 2
    assert "needs --target, --ratio or --max-cost" in capsys.readouterr().err
    assert main(["simplify", str(src), "-o", str(out), "--target", "100000", "--quiet"]) == 2
    assert "target must be in" in capsys.readouterr().err
    assert main(["simplify", str(src), "-o", str(out), "--isolation", "0.5", "--quiet"]) == 2
    assert "--isolation must be > 1, or 0 to keep every point; got 0.5" in capsys.readouterr().err
    assert (
        main(
            ["simplify", str(src), "-o", str(out), "--isolation", "0", "--ratio", "0.5", "--quiet"]
        )
        == 0
    )
