"""`jaxsimp demo` and `jaxsimp.procedural_points`: a point-cloud example that needs no data."""

import math
import re

import numpy as np
import pytest

import jaxsimp
from jaxsimp._cli import main

R, r = 1.0, 0.35  # the torus of procedural_points


def test_procedural_points_is_deterministic():
    a = jaxsimp.procedural_points(3000, seed=3)
    b = jaxsimp.procedural_points(3000, seed=3)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a.points, jaxsimp.procedural_points(3000, seed=4).points)
    assert a.points.shape == a.normals.shape == (3000, 3)
    assert a.points.dtype == a.normals.dtype == np.float32


def test_procedural_points_lie_on_the_torus_uniformly_by_area():
    cloud = jaxsimp.procedural_points(20_000)
    p = cloud.points.astype(np.float64)
    radial = np.hypot(p[:, 0], p[:, 1])
    np.testing.assert_allclose(np.hypot(radial - R, p[:, 2]), r, atol=1e-6)
    # The normal is the unit vector from the tube's centre circle to the point.
    centre = np.stack([p[:, 0] / radial * R, p[:, 1] / radial * R, np.zeros(len(p))], 1)
    np.testing.assert_allclose(cloud.normals, (p - centre) / r, atol=1e-5)
    # Area of the outer half (cos v > 0) over the whole: (πR + 2r) / (2πR) ≈ 0.611 (0.5 if the
    # parameters were uniform); 20,000 points give a standard deviation of 0.0035.
    outer = np.mean(radial > R)
    assert abs(outer - (math.pi * R + 2 * r) / (2 * math.pi * R)) < 0.015


def test_procedural_reference_is_a_closed_outward_torus():
    cloud = jaxsimp.procedural_points(10, around=64, across=24)
    v, f = cloud.vertices, cloud.faces
    assert f.shape == (2 * 64 * 24, 3) and f.dtype == np.int32
    radial = np.hypot(v[:, 0], v[:, 1])
    np.testing.assert_allclose(np.hypot(radial - R, v[:, 2]), r, atol=1e-12)
    topo = jaxsimp.topology_report(f, len(v))
    assert (topo.boundary_loops, topo.non_manifold_edges) == (0, 0)
    tri = v[f]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    mid = tri.mean(axis=1)
    ring = mid.copy()
    ring[:, 2] = 0
    ring *= R / np.linalg.norm(ring, axis=1, keepdims=True)
    assert (np.einsum("ij,ij->i", normal, mid - ring) > 0).all()


def test_procedural_points_rejects_bad_sizes():
    with pytest.raises(ValueError, match="n must be >= 1, got 0"):
        jaxsimp.procedural_points(0)
    with pytest.raises(ValueError, match="around and across must be >= 3, got 2, 8"):
        jaxsimp.procedural_points(10, around=2, across=8)


def _rows(text: str) -> dict[str, list[str]]:
    """The demo table's rows by pipeline label: [points, faces, RMS %, Hausdorff %, seconds]."""
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in re.split(r"[│┃|]", line)[1:-1]]
        if len(cells) == 6 and cells[0] in ("octree", "dso", "dso + fit"):
            rows[cells[0]] = cells[1:]
    return rows


def test_demo_prints_small_errors_and_writes_its_files(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out)]) == 0
    rows = _rows(capsys.readouterr().out)
    assert set(rows) == {"octree", "dso", "dso + fit"}
    for label, (points, faces, rms, hausdorff, seconds) in rows.items():
        rms, hausdorff = float(rms), float(hausdorff)
        assert math.isfinite(rms) and math.isfinite(hausdorff) and float(seconds) >= 0
        # 10 % of 20,000 points; a closed mesh over V vertices has 2V faces (genus 1).
        assert abs(int(points) - 2000) <= 200, label
        assert 0 < rms < 1.0 and rms <= hausdorff < 5.0, label
        mesh = jaxsimp.read_points(out / f"{label.replace(' + ', '_')}.ply")
        assert (len(mesh.points), len(mesh.faces)) == (int(points), int(faces)), label
    # The fit lowers the error of the interpolating dso mesh.
    assert float(rows["dso + fit"][2]) < float(rows["dso"][2])
    cloud = jaxsimp.procedural_points(20_000)
    written = jaxsimp.read_points(out / "torus.npz")
    np.testing.assert_array_equal(written.points, cloud.points)
    np.testing.assert_array_equal(written.normals, cloud.normals)
    reference = jaxsimp.read_points(out / "reference.ply")
    np.testing.assert_array_equal(reference.faces, cloud.faces)


def test_demo_errors_are_one_line_and_write_nothing(tmp_path, capsys):
    assert main(["demo", "--points", "10"]) == 2
    assert (
        capsys.readouterr().err.strip() == "jaxsimp demo: error: --points must be >= 1000, got 10"
    )
    blocker = tmp_path / "file"
    blocker.write_bytes(b"")
    assert main(["demo", "--points", "1000", "-o", str(blocker)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(blocker) in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
