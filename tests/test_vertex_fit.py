"""fit_vertices: plane-quadric vertex placement against closed forms and a known surface."""

import json

import numpy as np
import pytest
import trimesh

import jaxsimp
from jaxsimp._cli import main


def test_vertex_between_two_planes_moves_to_their_edge_by_the_closed_form():
    # Points on the planes x = 0 and y = 0 along the z axis; one vertex near the edge, one far
    # away so that every point is nearest the first. Minimiser of
    # N₁x² + N₂y² + λ(|v − v₀|²) with λ = r(N₁ + N₂):
    # x = λx₀ / (N₁ + λ), y = λy₀ / (N₂ + λ), z = z₀.
    z = np.linspace(-0.2, 0.2, 21)
    on_x0 = np.stack([np.zeros(21), np.full(21, 0.01), z], 1)
    on_y0 = np.stack([np.full(30, 0.01), np.zeros(30), np.linspace(-0.2, 0.2, 30)], 1)
    points = np.concatenate([on_x0, on_y0])
    normals = np.concatenate([np.tile([1.0, 0, 0], (21, 1)), np.tile([0, 1.0, 0], (30, 1))])
    v0 = np.array([[0.05, 0.04, 0.1], [50.0, 50.0, 50.0]])
    r = 0.01
    got = jaxsimp.fit_vertices(
        v0, points, normals=normals, regularization=r, max_shift=1e9, iterations=1
    )
    lam = r * 51
    expect = [lam * 0.05 / (21 + lam), lam * 0.04 / (30 + lam), 0.1]
    np.testing.assert_allclose(got[0], expect, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(got[1], v0[1].astype(np.float32))  # no point: stays


def test_flat_cloud_keeps_vertices_on_the_plane_and_shift_is_clamped():
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.uniform(-1, 1, (4000, 2)), np.zeros((4000, 1))], 1)
    normals = np.tile([0, 0, 1.0], (4000, 1))
    g = np.linspace(-0.9, 0.9, 10)  # vertex spacing 0.2
    grid = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    v0 = np.concatenate([grid, np.full((100, 1), 0.05)], 1)
    for iterations in (1, 2, 3):
        got = jaxsimp.fit_vertices(
            v0, points, normals=normals, regularization=0.01, iterations=iterations
        )
        # Each pass leaves λ / (1 + λ) of the lift (λ = 0.01 per point); no tangential drift on
        # a plane.
        np.testing.assert_allclose(got[:, 2], 0.05 * (0.01 / 1.01) ** iterations, rtol=1e-4)
        np.testing.assert_allclose(got[:, :2], v0[:, :2], atol=1e-6)
    # A lift of 0.5 would move 0.5: the total move is clamped to max_shift · spacing = 0.5 · 0.2.
    v0[:, 2] = 0.5
    np.testing.assert_allclose(
        jaxsimp.fit_vertices(v0, points, normals=normals, max_shift=0.5)[:, 2], 0.4, rtol=1e-5
    )
    np.testing.assert_array_equal(
        jaxsimp.fit_vertices(v0, points, normals=normals, max_shift=0.0), v0.astype(np.float32)
    )


def test_moves_that_turn_a_face_over_are_backed_off():
    from jaxsimp._mesh._vertex_fit import _unfold

    # A fan of four triangles around vertex 0 at the origin, counter-clockwise seen from +z.
    v0 = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
    v = v0.copy()
    v[0] = [1.6, 0.0, 0.0]  # past the rim edge (1, 0)–(0, 1): faces turn over
    got = _unfold(v0, v, faces)
    normals = np.cross(got[faces[:, 1]] - got[faces[:, 0]], got[faces[:, 2]] - got[faces[:, 0]])
    assert np.all(normals[:, 2] > 0)
    np.testing.assert_allclose(got[0], [0.8, 0, 0])  # halved once: inside the rim diamond again
    np.testing.assert_array_equal(
        got[1:], v0[1:] * 1.0
    )  # the rim never moved: its scale is irrelevant
    np.testing.assert_array_equal(
        _unfold(v0, v0 + [0, 0, 0.1], faces), v0 + [0, 0, 0.1]
    )  # nothing turns


def test_fitted_sphere_mesh_is_closer_to_the_surface():
    sphere = trimesh.creation.icosphere(subdivisions=5)
    dense, faces = sphere.vertices, sphere.faces
    s = jaxsimp.simplify(dense, method="dso", ratio=0.05)
    mesh = jaxsimp.reconstruct(s.points, s.normals)
    fitted = jaxsimp.fit_vertices(mesh.vertices, dense)  # normals estimated
    before = jaxsimp.mesh_error(mesh.vertices, mesh.faces, dense, faces, samples=20_000)
    after = jaxsimp.mesh_error(fitted, mesh.faces, dense, faces, samples=20_000)
    # Chords lie inside the sphere: the fit pushes vertices out so the faces straddle it.
    assert (
        np.linalg.norm(fitted, axis=1).mean()
        > 1.0
        > np.linalg.norm(mesh.vertices, axis=1).mean() - 1e-6
    )
    assert after["rms"] < 0.7 * before["rms"]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"regularization": 0.0}, "regularization must be > 0, got 0.0"),
        ({"max_shift": -1.0}, "max_shift must be >= 0, got -1.0"),
        ({"iterations": 0}, "iterations must be >= 1, got 0"),
        (
            {"faces": np.array([[0, 1, 3]])},
            r"faces must be \[T, 3\] indices in \[0, 3\), got shape \(1, 3\), range 0..3",
        ),
        (
            {"normals": np.ones((5, 3))},
            r"normals shape \(5, 3\) differs from points shape \(10, 3\)",
        ),
    ],
)
def test_misuse_names_the_parameter(kwargs, message):
    with pytest.raises(ValueError, match=message):
        jaxsimp.fit_vertices(np.eye(3), np.random.default_rng(1).normal(size=(10, 3)), **kwargs)


def test_cli_fit_lowers_the_reported_error(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=4)
    src = tmp_path / "sphere.npz"
    np.savez(src, points=sphere.vertices.astype(np.float32), faces=sphere.faces.astype(np.int32))
    rms = {}
    for fit in (False, True):
        report = tmp_path / f"r{fit}.json"
        args = [
            "reconstruct",
            str(src),
            "-o",
            str(tmp_path / f"s{fit}.ply"),
            "--ratio",
            "0.1",
            "--method",
            "dso",
            "--samples",
            "5000",
            "--quiet",
            "--report",
            str(report),
        ] + (["--fit"] if fit else ["--no-fit"])
        assert main(args) == 0
        r = json.loads(report.read_text())
        assert r["fit"] is fit and r["levels"][0]["non_manifold_edges"] == 0
        rms[fit] = r["levels"][0]["error"]["rms"]
    assert rms[True] < 0.7 * rms[False]
    # The defaults are the best measured pipeline: dso to 10 % of the points, then the fit.
    default = tmp_path / "default.json"
    out = tmp_path / "default.ply"
    args = ["reconstruct", str(src), "-o", str(out), "--samples", "5000", "--quiet"]
    assert main([*args, "--report", str(default)]) == 0
    r = json.loads(default.read_text())
    assert (r["method"], r["fit"], r["order"]) == ("dso", True, "feature")
    assert r["levels"][0]["points"] == round(0.1 * len(sphere.vertices))
    assert r["levels"][0]["error"]["rms"] == rms[True]
