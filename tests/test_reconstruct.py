import numpy as np
import pytest

import jaxsimp


def fibonacci_sphere(n):
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], 1)


def jittered_torus(nu=60, nv=24, big=1.0, small=0.4, seed=0):
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    u = ((u + rng.uniform(-0.3, 0.3, u.shape) + 0.5 * (v % 2)) * 2 * np.pi / nu).ravel()
    v = ((v + rng.uniform(-0.3, 0.3, v.shape)) * 2 * np.pi / nv).ravel()
    ring = big + small * np.cos(v)
    points = np.stack([ring * np.cos(u), ring * np.sin(u), small * np.sin(v)], 1)
    normals = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], 1)
    return points, normals


def face_normals(mesh):
    v = mesh.vertices.astype(np.float64)[mesh.faces]
    return np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])


def assert_oriented_manifold(mesh, loops, euler):
    report = jaxsimp.topology_report(mesh.faces, len(mesh.vertices))
    assert report.non_manifold_edges == 0
    assert report.inconsistent_edges == 0
    assert report.non_manifold_vertices == 0
    assert report.boundary_loops == loops
    assert report.euler_characteristic == euler


def test_sphere_is_closed_oriented_outward_and_keeps_the_points():
    points = fibonacci_sphere(800)
    mesh = jaxsimp.reconstruct(points, 3.0 * points)  # normals need not be unit
    assert_oriented_manifold(mesh, loops=0, euler=2)
    assert len(mesh.faces) == 2 * len(points) - 4
    np.testing.assert_array_equal(mesh.vertices, points.astype(np.float32))
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", face_normals(mesh), centroids) > 0)


def test_flipped_normals_flip_every_face():
    points = fibonacci_sphere(400)
    inward = jaxsimp.reconstruct(points, -points)
    centroids = inward.vertices[inward.faces].mean(axis=1)
    assert np.all(np.einsum("ij,ij->i", face_normals(inward), centroids) < 0)


def test_hemisphere_has_exactly_its_rim_as_boundary():
    points = fibonacci_sphere(1600)
    points = points[points[:, 2] > 0]
    mesh = jaxsimp.reconstruct(points, points)
    assert_oriented_manifold(mesh, loops=1, euler=1)
    (rim,) = jaxsimp.internal.boundary_loops(mesh.faces, len(points))
    # The rim is the lowest ring of samples, nothing from the interior of the cap.
    assert np.all(points[rim, 2] < 0.1)


def test_torus_is_closed_with_genus_one():
    points, normals = jittered_torus()
    mesh = jaxsimp.reconstruct(points, normals)
    assert_oriented_manifold(mesh, loops=0, euler=0)


def test_small_holes_are_filled_and_wide_ones_kept():
    points, normals = jittered_torus()
    raw = jaxsimp.reconstruct(points, normals, max_hole_edges=0)
    filled = jaxsimp.internal.fill_small_holes(raw.vertices, raw.faces, max_edges=64)
    assert jaxsimp.topology_report(filled, len(points)).boundary_loops == 0
    np.testing.assert_array_equal(filled[: len(raw.faces)], raw.faces)
    # A disc cut out of the sphere is a hole of the input: no fill closes it.
    sphere = fibonacci_sphere(1600)
    holed = sphere[sphere[:, 2] < 0.8]
    mesh = jaxsimp.reconstruct(holed, holed)
    assert jaxsimp.topology_report(mesh.faces, len(holed)).boundary_loops == 1


def test_topology_report_on_hand_built_faces():
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    assert jaxsimp.topology_report(tetra, 4) == jaxsimp.TopologyReport(0, 0, 0, 0, 0, 2, 0, 1)
    same_direction = np.array([[0, 1, 2], [0, 1, 3]])
    report = jaxsimp.topology_report(same_direction, 4)
    assert report.inconsistent_edges == 1 and report.boundary_loops == 1
    fin = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    assert jaxsimp.topology_report(fin, 5).non_manifold_edges == 1
    bowtie = np.array([[0, 1, 2], [0, 3, 4]])
    report = jaxsimp.topology_report(bowtie, 5)
    assert report.non_manifold_vertices == 1 and report.boundary_loops == 2
    assert jaxsimp.topology_report(tetra[:3], 4).boundary_loops == 1


def test_topology_report_counts_pieces_and_vertices_in_no_face():
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    # Two separate tetrahedra (vertices 0-3 and 5-8) and vertex 4 in no face.
    report = jaxsimp.topology_report(np.concatenate([tetra, tetra + 5]), 9)
    assert report.components == 2 and report.unreferenced_vertices == 1
    assert report.euler_characteristic == 4  # 2 per closed sphere-like piece
    assert report.boundary_loops == 0 and report.non_manifold_vertices == 0
    # Two triangles meeting at one vertex are two edge-connected pieces.
    bowtie = jaxsimp.topology_report(np.array([[0, 1, 2], [0, 3, 4]]), 7)
    assert (bowtie.components, bowtie.unreferenced_vertices) == (2, 2)
    empty = jaxsimp.topology_report(np.zeros((0, 3), np.int64), 3)
    assert (empty.components, empty.unreferenced_vertices, empty.euler_characteristic) == (0, 3, 0)


def test_pinches_and_scraps_on_hand_built_faces():
    from jaxsimp._mesh._topology import drop_small_components, minor_fan_faces

    bowtie = np.array([[0, 1, 2], [0, 3, 4], [0, 4, 5]])  # two fans meet at vertex 0
    np.testing.assert_array_equal(minor_fan_faces(bowtie, 6), [0])
    tetra = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    assert len(minor_fan_faces(tetra, 4)) == 0
    scrap = np.array([[4, 5, 6]])
    kept = drop_small_components(np.concatenate([tetra, scrap]), 7, min_faces=2)
    np.testing.assert_array_equal(kept, tetra)


def test_merge_dummy_vertices_removes_them_and_keeps_a_closed_manifold():
    real = fibonacci_sphere(900)
    rng = np.random.default_rng(0)
    dummies = rng.normal(size=(120, 3))
    dummies /= np.linalg.norm(dummies, axis=1, keepdims=True)
    points = np.concatenate([real, dummies])
    is_dummy = np.r_[np.zeros(len(real), bool), np.ones(len(dummies), bool)]
    mesh = jaxsimp.reconstruct(points, points)
    merged, kept = jaxsimp.merge_dummy_vertices(mesh, is_dummy)
    np.testing.assert_array_equal(kept, np.arange(len(real)))
    np.testing.assert_array_equal(merged.vertices, real.astype(np.float32))
    assert_oriented_manifold(merged, loops=0, euler=2)


@pytest.mark.parametrize(
    "points, error",
    [
        (np.zeros((3, 3)), jaxsimp.ReconstructionError),
        (np.full((10, 3), np.nan), jaxsimp.ReconstructionError),
    ],
)
def test_bad_data_raises_reconstruction_error(points, error):
    with pytest.raises(error):
        jaxsimp.reconstruct(points, np.ones_like(points))


def test_misuse_names_the_parameter():
    p = fibonacci_sphere(50)
    with pytest.raises(ValueError, match="k must"):
        jaxsimp.reconstruct(p, p, k=4)
    with pytest.raises(ValueError, match="normals shape"):
        jaxsimp.reconstruct(p, p[:10])
    with pytest.raises(ValueError, match="min_votes"):
        jaxsimp.reconstruct(p, p, min_votes=4)
    with pytest.raises(jaxsimp.ReconstructionError, match="zero length"):
        jaxsimp.reconstruct(p, np.zeros_like(p))
    with pytest.raises(ValueError, match="is_dummy"):
        jaxsimp.merge_dummy_vertices(jaxsimp.reconstruct(p, p), np.zeros(3, bool))
