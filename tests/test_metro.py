import numpy as np
import pytest

import jaxsimp
from jaxsimp._mesh._metro import TriangleIndex, closest_points_on_triangles

SQUARE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
SQUARE_F = np.array([[0, 1, 2], [0, 2, 3]])


def test_square_against_itself_shifted_by_d_is_d_over_the_diagonal():
    d = 0.05
    err = jaxsimp.mesh_error(SQUARE_V + [0, 0, d], SQUARE_F, SQUARE_V, SQUARE_F, samples=2000)
    expect = d / np.sqrt(2.0)
    for key in ("hausdorff", "rms", "mean", "max_a_to_ref", "rms_ref_to_a", "mean_ref_to_a"):
        assert err[key] == pytest.approx(expect, rel=1e-12)
    assert err["diagonal"] == pytest.approx(np.sqrt(2.0))


def test_mesh_against_itself_is_zero_and_one_sided_errors_differ():
    assert (
        jaxsimp.mesh_error(SQUARE_V, SQUARE_F, SQUARE_V, SQUARE_F, samples=500)["hausdorff"] < 1e-15
    )
    # Half the square: every point of it lies on the full square, not the other way round.
    err = jaxsimp.mesh_error(SQUARE_V, SQUARE_F[:1], SQUARE_V, SQUARE_F, samples=20000)
    assert err["max_a_to_ref"] < 1e-15
    # The farthest point of the missing half, corner (0, 1), is 1/√2 from the diagonal.
    assert err["max_ref_to_a"] == pytest.approx(0.5, abs=1e-12)  # (1/√2) / √2


def test_closest_point_matches_a_dense_barycentric_search():
    rng = np.random.default_rng(3)
    tri = rng.normal(size=(40, 3, 3))
    x = 2.0 * rng.normal(size=(40, 3))
    got = closest_points_on_triangles(x, tri[:, 0], tri[:, 1], tri[:, 2])
    g = np.linspace(0.0, 1.0, 301)
    i, j = np.meshgrid(g, g)
    keep = i + j <= 1
    bary = np.stack([1 - i[keep] - j[keep], i[keep], j[keep]], 1)
    for t in range(len(x)):
        grid = np.linalg.norm(bary @ tri[t] - x[t], axis=1).min()
        exact = np.linalg.norm(got[t] - x[t])
        assert exact <= grid + 1e-12 and grid - exact < 5e-3 * np.abs(tri[t]).max()


def test_triangle_index_equals_brute_force_with_a_skinny_triangle():
    rng = np.random.default_rng(1)
    v = rng.normal(size=(60, 3))
    f = rng.integers(0, 60, size=(80, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    v = np.vstack([v, [[6, 0, 0], [-6, 0.01, 0], [0, 0, 0.02]]])
    f = np.vstack([f, [[60, 61, 62]]])
    x = 1.5 * rng.normal(size=(500, 3))
    got = TriangleIndex(v, f).distances(x)
    xs, tri = np.repeat(x, len(f), axis=0), np.tile(v[f], (len(x), 1, 1))
    brute = np.linalg.norm(
        xs - closest_points_on_triangles(xs, tri[:, 0], tri[:, 1], tri[:, 2]), axis=1
    )
    np.testing.assert_allclose(got, brute.reshape(len(x), len(f)).min(axis=1), rtol=0, atol=1e-14)


def test_mesh_error_rejects_misuse():
    with pytest.raises(ValueError, match="samples"):
        jaxsimp.mesh_error(SQUARE_V, SQUARE_F, SQUARE_V, SQUARE_F, samples=0)
    with pytest.raises(ValueError, match="ref_faces index"):
        jaxsimp.mesh_error(SQUARE_V, SQUARE_F, SQUARE_V, SQUARE_F + 5)
