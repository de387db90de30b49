"""The octree's coplanarity PCA as a jitted kernel (`internal.cell_variation`): σ and relevant
points on hand-built cells, and the same octree as the NumPy path (synthetic clouds always,
the shared scans when present)."""

import jax
import numpy as np
import pytest

import jaxsimp
from jaxsimp import internal
from jaxsimp._points._octree import BACKENDS, octree_for_target


def _cells(groups, *, level=0, num_cells=8):
    """Points [N, 3] given per cell (lists of rows), with their cell ids and indices."""
    x = np.concatenate([np.asarray(g, np.float64) for g in groups])
    cells = np.repeat(np.arange(len(groups), dtype=np.int32), [len(g) for g in groups])
    with jax.enable_x64(True):
        sigma, relevant = internal.cell_variation(
            x, cells, np.arange(x.shape[0], dtype=np.int32), level=level, num_cells=num_cells
        )
        return np.asarray(sigma), np.asarray(relevant)


def test_variation_and_relevant_point_of_hand_built_cells():
    c = np.array([0.5, 0.5, 0.5])
    square = c + 0.1 * np.array([[1, 1, 0], [1, -1, 0], [-1, 1, 0], [-1, -1, 0], [0, 0, 0.0]])
    # ±a, ±b, ±c on the axes: covariance diag(a², b², c²)/3, σ = c² / (a² + b² + c²).
    axes = c + np.concatenate([s * np.diag([0.3, 0.2, 0.1]) for s in (1, -1)])
    pair = [[0.2, 0.2, 0.2], [0.4, 0.4, 0.4]]  # equidistant from the centroid: lower index
    sigma, relevant = _cells([square, axes, [c], pair])
    np.testing.assert_allclose(sigma[:4], [0.0, 0.01 / 0.14, 0.0, 0.0], atol=1e-15)
    # The square's centre (row 4) is its centroid; ±0.1 on z (rows 7 and 10) tie for the axes.
    np.testing.assert_array_equal(relevant[:4], [4, 7, 11, 12])
    # Empty cells: σ 0 and no point.
    np.testing.assert_array_equal(sigma[4:], 0.0)
    np.testing.assert_array_equal(relevant[4:], np.iinfo(np.int32).max)


def test_variation_is_computed_in_each_cells_own_frame():
    rng = np.random.default_rng(0)
    # One cell at level 7, far from the origin of the root cube: the same σ as the cell at
    # the origin scaled by 2^7, to float64 rounding.
    local = 0.5 + 0.3 * rng.normal(size=(40, 3)) * [1.0, 0.6, 0.05]
    local = np.clip(local, 0.01, 0.99)
    deep = (np.array([90, 3, 127]) + local) / 2**7
    (s7,), (r7,) = (a[:1] for a in _cells([deep], level=7, num_cells=2))
    (s0,), (r0,) = (a[:1] for a in _cells([local], level=0, num_cells=2))
    assert s7 == pytest.approx(s0, rel=1e-12) and r7 == r0
    assert 0.0 < s0 < 0.01


def _same(a, b):
    np.testing.assert_array_equal(a.indices, b.indices)
    np.testing.assert_array_equal(a.dummy, b.dummy)
    for field in ("level", "key", "parent", "relevant", "count", "near_surface", "leaf"):
        np.testing.assert_array_equal(getattr(a.cells, field), getattr(b.cells, field))
    # σ is stored in float32; a flat cell's λ0 is rounding noise of order 1e-11 either way.
    np.testing.assert_allclose(a.cells.variation, b.cells.variation, rtol=1e-6, atol=1e-9)


def _wavy(n=4000, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2))
    return np.c_[xy, 0.15 * np.sin(6 * xy[:, 0]) * np.cos(4 * xy[:, 1])]


def test_jax_backend_keeps_the_same_points_as_numpy():
    x = _wavy(2500)
    nrm, _, _ = jaxsimp.estimate_normals(x, k=12)
    _same(*(internal.octree_simplify(x, nrm, flatness=0.005, backend=b) for b in BACKENDS))
    options = dict(base_share=0.9, max_depth=12, min_depth=None, near_surface=True, dummies=True)
    (fa, da, a), (fb, db, b) = (
        octree_for_target(x, nrm, target=x.shape[0] // 8, backend=b, **options) for b in BACKENDS
    )
    assert (fa, da) == (fb, db)
    _same(a, b)


def test_backend_is_checked():
    x = _wavy(200)
    with pytest.raises(ValueError, match="backend"):
        internal.octree_simplify(x, np.tile([0, 0, 1.0], (200, 1)), flatness=0.01, backend="gpu")


@pytest.mark.data
def test_jax_backend_keeps_the_same_points_on_the_bunny(data_dir):
    x = np.load(data_dir / "points" / "bunny.npz")["points"]
    nrm, _, _ = jaxsimp.estimate_normals(x, k=16)
    options = dict(base_share=0.9, max_depth=12, min_depth=None, near_surface=True, dummies=True)
    (fa, da, a), (fb, db, b) = (
        octree_for_target(x, nrm, target=x.shape[0] // 10, backend=b, **options) for b in BACKENDS
    )
    assert (fa, da) == (fb, db) and a.indices.size == pytest.approx(x.shape[0] // 10, rel=0.02)
    _same(a, b)
