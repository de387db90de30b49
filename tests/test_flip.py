"""flip_edges: error-driven edge flips over a point cloud."""

import numpy as np
import pytest

import jaxsimp

# A quad folded along one diagonal or the other: the valley (0–2 low) or the ridge (1–3 high).
QUAD = np.array([[0, 0, 0], [1, 0, 1], [1, 1, 0], [0, 1, 1]], dtype=np.float64)
VALLEY = np.array([[0, 1, 2], [0, 2, 3]])
RIDGE = np.array([[3, 0, 1], [1, 2, 3]])


def _on_faces(v, f, n=400, seed=0):
    return jaxsimp.sample_surface(v, f, count=n, seed=seed)


def _canonical(faces):
    """Faces as sets of rotation-normalised rows (orientation kept, start vertex not)."""
    f = np.asarray(faces)
    rows = [tuple(np.roll(r, -int(np.argmin(r)))) for r in f]
    return sorted(rows)


def test_the_diagonal_the_points_lie_on_wins():
    flipped = jaxsimp.flip_edges(QUAD, VALLEY, _on_faces(QUAD, RIDGE))
    assert _canonical(flipped) == _canonical(RIDGE)
    # Points on the valley: nothing to gain, nothing flips.
    np.testing.assert_array_equal(jaxsimp.flip_edges(QUAD, VALLEY, _on_faces(QUAD, VALLEY)), VALLEY)
    # A flip that would turn a face past max_turn from the old pair (55° here) is refused.
    np.testing.assert_array_equal(
        jaxsimp.flip_edges(QUAD, VALLEY, _on_faces(QUAD, RIDGE), max_turn=50.0), VALLEY
    )
    np.testing.assert_array_equal(
        jaxsimp.flip_edges(QUAD, VALLEY, _on_faces(QUAD, RIDGE), passes=0), VALLEY
    )


def _grid(n, diagonal):
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x, y = i.ravel() / (n - 1), j.ravel() / (n - 1)
    v = np.stack([x, y, (x + y) ** 2], 1)
    q = (i[:-1, :-1] * n + j[:-1, :-1]).ravel()
    p00, p10, p11, p01 = q, q + n, q + n + 1, q + 1
    if diagonal == "main":
        f = np.concatenate([np.stack([p00, p10, p11], 1), np.stack([p00, p11, p01], 1)])
    else:
        f = np.concatenate([np.stack([p00, p10, p01], 1), np.stack([p10, p11, p01], 1)])
    return v, f


def test_edges_turn_to_the_flat_direction_of_a_curved_sheet():
    # z = (x + y)²: straight along x + y = const. The grid's main diagonals cross the
    # curvature; the anti-diagonals follow the flat direction and are the exact choice.
    v, main = _grid(9, "main")
    _, anti = _grid(9, "anti")
    truth = jaxsimp.sample_surface(*_grid(65, "anti"), count=20000, seed=1)
    flipped = jaxsimp.flip_edges(v, main, truth)
    rms = lambda f: float(np.sqrt(np.mean(jaxsimp.point_to_mesh_distance(truth, v, f) ** 2)))  # noqa: E731
    assert rms(flipped) < 0.5 * rms(main)
    # Every quad ends on its anti-diagonal (then nothing gains more than rounding noise); the
    # mesh's topology is untouched.
    assert _canonical(flipped) == _canonical(anti)
    before, after = jaxsimp.topology_report(main, len(v)), jaxsimp.topology_report(flipped, len(v))
    assert after == before and after.non_manifold_edges == 0 and after.inconsistent_edges == 0
    normals = lambda f: np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # noqa: E731
    assert np.all(normals(flipped)[:, 2] > 0)  # still facing up: orientation kept


def test_bad_arguments_name_the_parameter():
    points = _on_faces(QUAD, RIDGE)
    with pytest.raises(ValueError, match="passes must be >= 0, got -1"):
        jaxsimp.flip_edges(QUAD, VALLEY, points, passes=-1)
    with pytest.raises(ValueError, match=r"max_turn must be in \(0, 180\) degrees, got 180"):
        jaxsimp.flip_edges(QUAD, VALLEY, points, max_turn=180.0)
    with pytest.raises(ValueError, match=r"faces must index \[0, 4\), got range 0..7"):
        jaxsimp.flip_edges(QUAD, VALLEY + 5 * (VALLEY == 2), points)
    with pytest.raises(ValueError, match=r"points must be \[N >= 1, 3\]"):
        jaxsimp.flip_edges(QUAD, VALLEY, np.zeros((0, 3)))
