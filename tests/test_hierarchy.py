import json

import numpy as np
import pytest
import trimesh
from pxr import Usd, UsdGeom
from test_reconstruct import fibonacci_sphere

import jaxsimp
from jaxsimp._cli import main


@pytest.fixture(scope="module")
def octree_sphere():
    points = fibonacci_sphere(3000).astype(np.float32)
    res = jaxsimp.internal.octree_simplify(points, points, flatness=0.002)
    idx = res.indices
    base, kept = jaxsimp.merge_dummy_vertices(
        jaxsimp.reconstruct(points[idx], points[idx]), res.dummy
    )
    return points, res, base, idx[kept]


def assert_levels_consistent(h):
    assert np.all(np.diff(h.counts) <= 0) and np.all(np.diff(h.errors) >= 0)
    for step in np.linspace(0, len(h.counts) - 1, 7).astype(int):
        assert len(h.indices(int(step))) == h.counts[step]


def test_depth_first_collapses_deepest_cells_first(octree_sphere):
    points, res, base, base_index = octree_sphere
    h = jaxsimp.internal.depth_first_hierarchy(points, res.cells, base, base_index)
    assert h.counts[0] == len(base_index) and h.counts[-1] == 1
    np.testing.assert_array_equal(h.indices(0), np.sort(base_index))
    assert_levels_consistent(h)
    # The deepest octree level present among the living cells never increases.
    level = res.cells.level.astype(int)
    deepest = [level[(h.born <= s) & (s < h.dies)].max() for s in range(0, len(h.counts), 5)]
    assert np.all(np.diff(deepest) <= 0)
    step = h.step(count=200)
    assert h.counts[step] <= 200 < h.counts[step - 1]


def test_depth_first_rejects_a_base_that_is_not_the_leaves(octree_sphere):
    points, res, base, base_index = octree_sphere
    with pytest.raises(ValueError, match="relevant points of the octree leaves"):
        jaxsimp.internal.depth_first_hierarchy(points, res.cells, base, base_index[::-1])


def capped_hemisphere():
    dome = fibonacci_sphere(2400)
    dome = dome[dome[:, 2] > 0.02]
    r = np.sqrt((np.arange(500) + 0.5) / 500) * 0.97
    a = np.arange(500) * np.pi * (3 - 5**0.5)
    disc = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(500)], 1)
    normals = np.concatenate([dome, np.tile([0.0, 0.0, -1.0], (500, 1))])
    return np.concatenate([dome, disc]), normals, len(dome)


def test_one_ring_reduction_thins_the_flat_cap_first():
    points, normals, n_dome = capped_hemisphere()
    base = jaxsimp.reconstruct(points, normals)
    h = jaxsimp.internal.one_ring_hierarchy(base, np.arange(len(points)))
    assert_levels_consistent(h)
    assert h.errors[0] == 0.0
    idx = h.indices(h.step(count=len(points) // 2))
    disc_left = np.mean(idx >= n_dome) / (1 - n_dome / len(points))
    dome_left = np.mean(idx < n_dome) / (n_dome / len(points))
    assert disc_left < 0.5 * dome_left
    # Removing flat-cap points costs nothing: the error stays ~0 while they go.
    assert h.errors[100] < 1e-6
    coarse = h.step(max_error=1e-3)
    assert h.errors[coarse] <= 1e-3 and (coarse == len(h.errors) - 1 or h.errors[coarse + 1] > 1e-3)


def test_hierarchy_step_misuse():
    points, normals, _ = capped_hemisphere()
    h = jaxsimp.internal.one_ring_hierarchy(
        jaxsimp.reconstruct(points, normals), np.arange(len(points))
    )
    with pytest.raises(ValueError, match="exactly one"):
        h.step(count=10, max_error=0.1)
    with pytest.raises(ValueError, match="step must be"):
        h.indices(len(h.counts))


def test_usd_variant_set_lists_every_level_with_its_points(tmp_path, octree_sphere):
    points, res, base, base_index = octree_sphere
    h = jaxsimp.internal.one_ring_hierarchy(base, base_index)
    levels = [base] + [
        m
        for _, m in jaxsimp.internal.level_meshes(
            points, points, h, [h.step(count=c) for c in (600, 150)]
        )
    ]
    path = tmp_path / "lod.usda"
    jaxsimp.write_lod_usd(path, levels, errors=[0.0, 0.1, 0.2])
    stage = Usd.Stage.Open(str(path))
    root = stage.GetDefaultPrim()
    variants = root.GetVariantSets().GetVariantSet("lod")
    assert sorted(variants.GetVariantNames()) == ["lod0", "lod1", "lod2"]
    assert variants.GetVariantSelection() == "lod0"
    for i, mesh in enumerate(levels):
        variants.SetVariantSelection(f"lod{i}")
        geom = UsdGeom.Mesh(stage.GetPrimAtPath("/LOD/mesh"))
        assert len(geom.GetPointsAttr().Get()) == len(mesh.vertices)
        np.testing.assert_array_equal(
            np.asarray(geom.GetFaceVertexIndicesAttr().Get()), mesh.faces.ravel()
        )
        assert geom.GetPrim().GetAttribute("jaxsimp:error").Get() == pytest.approx(0.1 * i)
    assert [len(m.vertices) for m in jaxsimp.read_lod_usd(path).values()] == [
        len(m.vertices) for m in levels
    ]


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_write_mesh_round_trips(tmp_path, suffix):
    points = fibonacci_sphere(200)
    mesh = jaxsimp.reconstruct(points, points)
    jaxsimp.write_mesh(tmp_path / f"m{suffix}", mesh)
    back = trimesh.load(tmp_path / f"m{suffix}", force="mesh", process=False)
    np.testing.assert_allclose(back.vertices, mesh.vertices, atol=1e-6)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    with pytest.raises(ValueError, match="mesh path"):
        jaxsimp.write_mesh(tmp_path / "m.stl", mesh)


def test_cli_reconstruct_writes_levels_and_a_metro_report(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=4)
    src = tmp_path / "sphere.npz"
    np.savez(src, points=sphere.vertices.astype(np.float32), faces=sphere.faces.astype(np.int32))
    out, report = tmp_path / "sphere.usda", tmp_path / "r.json"
    args = [
        "reconstruct",
        str(src),
        "-o",
        str(out),
        "--ratio",
        "0.5",
        "--counts",
        "400,100",
        "--order",
        "feature",
        "--samples",
        "2000",
        "--quiet",
        "--report",
        str(report),
    ]
    assert main(args) == 0
    rows = json.loads(report.read_text())["levels"]
    assert [r["points"] for r in rows][1:] == [400, 100]
    for row in rows:
        assert row["boundary_loops"] == 0 and row["non_manifold_edges"] == 0
        assert 0 < row["error"]["rms"] < 0.02
    assert list(jaxsimp.read_lod_usd(out)) == ["lod0", "lod1", "lod2"]


def _sphere_npz(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=4)
    src = tmp_path / "sphere.npz"
    np.savez(src, points=sphere.vertices.astype(np.float32), faces=sphere.faces.astype(np.int32))
    return src


def test_cli_summary_shows_the_topology_and_times_the_metro_error(tmp_path, capsys, monkeypatch):
    import re
    import time

    real = jaxsimp.mesh_error
    calls = []

    def slow_error(*args, **kwargs):
        calls.append(kwargs["samples"])
        time.sleep(0.5)
        return real(*args, **kwargs)

    monkeypatch.setattr(jaxsimp, "mesh_error", slow_error)
    src, out = _sphere_npz(tmp_path), tmp_path / "s.ply"
    report = tmp_path / "r.json"
    argv = ["reconstruct", str(src), "-o", str(out), "--ratio", "0.5", "--counts", "400"]
    assert main(argv + ["--samples", "2000", "--report", str(report)]) == 0
    err = capsys.readouterr().err
    assert calls == [2000, 2000]
    # The printed time covers the Metro error too (2 × 0.5 s of sleep here).
    total = float(re.search(r"level\(s\) in ([0-9.]+) s \(simplify", err).group(1))
    assert total >= 1.0 and "Metro error" in err
    seconds = json.loads(report.read_text())["seconds"]
    assert seconds["total"] >= seconds["simplify"] + seconds["error"] and seconds["error"] >= 1.0
    # Every level's line names the counts a broken surface shows.
    lines = [line for line in err.splitlines() if line.strip().startswith("lod")]
    assert len(lines) == 2
    for line in lines:
        assert re.search(r"\(0 in no face\), \d+ faces, 1 piece\(s\), χ 2, 0 boundary loops", line)
    rows = json.loads(report.read_text())["levels"]
    assert [(r["components"], r["unreferenced_vertices"]) for r in rows] == [(1, 0), (1, 0)]


def test_cli_quiet_skips_the_metro_error_unless_it_is_stored(tmp_path, capsys, monkeypatch):
    calls = []
    real = jaxsimp.mesh_error
    monkeypatch.setattr(jaxsimp, "mesh_error", lambda *a, **k: calls.append(1) or real(*a, **k))
    src = _sphere_npz(tmp_path)
    argv = ["--ratio", "0.5", "--levels", "2", "--samples", "500", "--quiet"]
    assert main(["reconstruct", str(src), "-o", str(tmp_path / "s.ply"), *argv]) == 0
    assert calls == [] and capsys.readouterr().err == ""
    assert (tmp_path / "s_lod1.ply").exists()
    # A USD file stores each level's error (jaxsimp:error): computed even when quiet.
    assert main(["lod", str(src), "-o", str(tmp_path / "s.usda"), *argv]) == 0
    assert calls == [1, 1]


def test_cli_errors_exit_codes(tmp_path, capsys):
    assert main(["lod", str(tmp_path / "x.npz"), "-o", str(tmp_path / "x.ply")]) == 2
    assert main(["reconstruct", str(tmp_path / "missing.npz"), "-o", str(tmp_path / "y.ply")]) == 1
    with pytest.raises(SystemExit) as bad_counts:
        main(["reconstruct", "a.npz", "-o", "b.ply", "--counts", "3"])
    assert bad_counts.value.code == 2


@pytest.mark.parametrize("suffix", [".ply", ".obj", ".glb"])
def test_write_mesh_keeps_vertices_exactly_and_faces_in_order(tmp_path, suffix):
    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(40, 3))  # float64, as fit_vertices returns them
    faces = rng.permutation(np.stack([np.arange(38), np.arange(1, 39), np.arange(2, 40)], 1))
    path = tmp_path / f"m{suffix}"
    jaxsimp.write_mesh(path, jaxsimp.Mesh(vertices=vertices, faces=faces))
    back = trimesh.load(path, process=False, force="mesh")
    np.testing.assert_array_equal(np.asarray(back.faces), faces)
    if suffix == ".glb":  # glTF stores float32 positions
        np.testing.assert_array_equal(np.asarray(back.vertices), vertices.astype(np.float32))
    else:
        np.testing.assert_array_equal(np.asarray(back.vertices), vertices)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]
