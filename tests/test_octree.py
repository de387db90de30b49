"""Octree coplanarity simplification: cell invariants, relevant points, near-surface split,
dummy vertices, and the bunny calibration trend."""

import numpy as np
import pytest

import jaxsimp


def _wavy(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2))
    z = 0.15 * np.sin(6 * xy[:, 0]) * np.cos(4 * xy[:, 1])
    return np.c_[xy, z]


def _check_cells(x, res):
    c = res.cells
    g = c.coords()
    nonroot = c.parent >= 0
    assert c.parent[0] == -1 and nonroot[1:].all()
    assert (c.parent[nonroot] < np.nonzero(nonroot)[0]).all()  # parents first
    np.testing.assert_array_equal(c.level[nonroot], c.level[c.parent[nonroot]] + 1)
    np.testing.assert_array_equal(g[nonroot] // 2, g[c.parent[nonroot]])
    assert c.count[c.leaf].sum() == x.shape[0]  # leaves partition the cloud
    # Each cell's relevant point lies in the cell.
    width = c.size / 2.0**c.level
    p = x[c.relevant]
    lo = c.origin + g * width[:, None]
    assert ((p >= lo - 1e-9) & (p <= lo + width[:, None] + 1e-9)).all()


def test_cells_partition_and_relevant_point_is_closest_to_centroid():
    x = _wavy()
    nrm, _, _ = jaxsimp.estimate_normals(x, k=12)
    res = jaxsimp.internal.octree_simplify(x, nrm, flatness=0.01, dummies=False)
    _check_cells(x, res)
    c = res.cells
    u = (x - c.origin) / c.size
    for cell in np.nonzero(c.leaf)[0][:40]:
        g, lvl = c.coords()[cell], int(c.level[cell])
        inside = np.all(np.minimum((u * 2**lvl).astype(int), 2**lvl - 1) == g, axis=1)
        pts = np.nonzero(inside)[0]
        assert pts.size == c.count[cell]
        d = np.linalg.norm(x[pts] - x[pts].mean(0), axis=1)
        assert d[pts == c.relevant[cell]][0] == pytest.approx(d.min(), abs=1e-6)
    assert res.indices.size == c.leaf.sum() and not res.dummy.any()
    # A smaller flatness keeps more points.
    finer = jaxsimp.internal.octree_simplify(x, nrm, flatness=0.001, dummies=False)
    assert finer.indices.size > res.indices.size


def test_flat_input_stops_at_min_depth():
    rng = np.random.default_rng(1)
    x = np.c_[rng.random((500, 2)), np.zeros(500)]
    res = jaxsimp.internal.octree_simplify(
        x, np.tile([0, 0, 1.0], (500, 1)), flatness=0.001, min_depth=2, dummies=False
    )
    assert res.cells.level[res.cells.leaf].max() == 2 and res.indices.size == 16


def test_near_surface_cells_split_two_sheets():
    # A thin slab: two facing sheets 0.004 apart (inside one cell down to level 7), normals ±z.
    rng = np.random.default_rng(2)
    xy = rng.random((2000, 2))
    x = np.r_[np.c_[xy[:1000], np.full(1000, 0.302)], np.c_[xy[1000:], np.full(1000, 0.298)]]
    x = np.r_[x, [[0, 0, 0], [1, 1, 1.0]]]  # corners so the root cube is not itself flat
    nrm = np.r_[
        np.tile([0, 0, 1.0], (1000, 1)), np.tile([0, 0, -1.0], (1000, 1)), [[1, 0, 0], [1, 0, 0]]
    ]
    sheet = np.r_[np.zeros(1000), np.ones(1000), [2, 2]]
    off = jaxsimp.internal.octree_simplify(x, nrm, flatness=0.01, near_surface=False, dummies=False)
    on = jaxsimp.internal.octree_simplify(x, nrm, flatness=0.01, near_surface=True, dummies=False)
    assert on.cells.near_surface.any() and not off.cells.near_surface.any()
    # Without the test, leaves mix both sheets (the ear problem); with it, none does.
    assert len(np.unique(sheet[off.indices])) == 3

    def mixed(res):
        c = res.cells
        u = (x - c.origin) / c.size
        bad = 0
        for cell in np.nonzero(c.leaf & (c.count > 1))[0]:
            lvl = int(c.level[cell])
            inside = np.all(
                np.minimum((u * 2**lvl).astype(int), 2**lvl - 1) == c.coords()[cell], axis=1
            )
            bad += len(np.unique(sheet[inside])) > 1
        return bad

    assert mixed(off) > 0 and mixed(on) == 0
    _check_cells(x, on)


def test_dummy_vertices_where_a_big_leaf_meets_fine_cells():
    # A flat half (few big leaves) beside a bumpy half (deep leaves).
    rng = np.random.default_rng(3)
    xy = rng.random((6000, 2))
    z = np.where(xy[:, 0] > 0.5, 0.05 * np.sin(40 * xy[:, 0]) * np.sin(40 * xy[:, 1]), 0.0)
    x = np.c_[xy, z]
    nrm, _, _ = jaxsimp.estimate_normals(x, k=12)
    plain = jaxsimp.internal.octree_simplify(x, nrm, flatness=0.002, dummies=False)
    res = jaxsimp.internal.octree_simplify(x, nrm, flatness=0.002, dummies=True)
    extra = res.indices[res.dummy]
    assert extra.size > 0 and np.intersect1d(extra, plain.indices).size == 0
    np.testing.assert_array_equal(res.indices[~res.dummy], plain.indices)
    assert np.unique(res.indices).size == res.indices.size
    # In the flat half (level-2 leaves, 0.25 wide) only the leaves beside the bumpy half get them.
    flat = x[extra, 0] <= 0.5
    assert flat.any() and (x[extra[flat], 0] > 0.25).all()


def test_octree_arguments_are_checked():
    x = _wavy(200)
    nrm = np.tile([0, 0, 1.0], (200, 1))
    with pytest.raises(ValueError, match="flatness"):
        jaxsimp.internal.octree_simplify(x, nrm, flatness=0.5)
    with pytest.raises(ValueError, match="max_depth"):
        jaxsimp.internal.octree_simplify(x, nrm, flatness=0.01, max_depth=30)


@pytest.mark.data
def test_bunny_calibration_trend(data_dir):
    x = np.load(data_dir / "points" / "bunny.npz")["points"]
    nrm, _, _ = jaxsimp.estimate_normals(x, k=16)
    counts = [
        jaxsimp.internal.octree_simplify(x, nrm, flatness=f, dummies=False).indices.size
        for f in (0.005, 0.001)
    ]
    # Thesis fig. 4.4: 5,616 and 12,307 on its 34,838-point bunny; the trend must hold.
    assert 3000 < counts[0] < counts[1] < 16000


def test_one_subdivision_serves_every_flatness():
    # The target search reads counts from the thresholds of one subdivision; at each f they
    # must equal what a subdivision stopped at f keeps (leaves, dummies and cells).
    from jaxsimp._points._octree import _build, _Cut, _morton_order, _unit_cube

    x = _wavy(4000, seed=4)
    nrm, _, _ = jaxsimp.estimate_normals(x, k=12)
    u, lo, size = _unit_cube(x)
    code, idx = _morton_order(u, 10)
    cut = _Cut(
        _build(u, lo, size, nrm.astype(np.float64), code, idx, max_depth=10, min_depth=3),
        dummies=True,
    )
    counts = []
    for f in (1e-5, 3e-4, 2e-3, 1e-2, 0.05):
        direct = jaxsimp.internal.octree_simplify(x, nrm, flatness=f, max_depth=10, min_depth=3)
        read = cut.result(f)
        assert cut.count(f) == read.indices.size == direct.indices.size
        np.testing.assert_array_equal(read.indices, direct.indices)
        np.testing.assert_array_equal(read.dummy, direct.dummy)
        for name in ("level", "key", "parent", "relevant", "count", "leaf"):
            np.testing.assert_array_equal(getattr(read.cells, name), getattr(direct.cells, name))
        counts.append(read.indices.size)
    assert counts == sorted(counts, reverse=True) and counts[0] > counts[-1]


def test_search_result_is_repeated_by_its_flatness():
    x = _wavy(3000, seed=5)
    found = jaxsimp.simplify(x, target=300)
    again = jaxsimp.simplify(x, flatness=found.flatness, min_depth=found.min_depth)
    np.testing.assert_array_equal(found.indices, again.indices)
    assert abs(found.indices.size - 300) < 30


def test_two_point_cells_keep_the_lower_index():
    # 16 level-2 cells of a flat square, two points each, mirrored about the cell centre:
    # both are equally close to the centroid, so the lower input index must win.
    centres = (np.stack(np.meshgrid(np.arange(4), np.arange(4)), -1).reshape(-1, 2) + 0.5) / 4
    d = np.array([0.05, 0.03])
    pairs = np.r_[centres + d, centres - d]
    x = np.c_[pairs, np.zeros(32)]
    x = np.r_[x, [[0, 0, 0], [1, 1, 0]]][np.random.default_rng(6).permutation(34)]
    res = jaxsimp.internal.octree_simplify(
        x, np.tile([0, 0, 1.0], (34, 1)), flatness=0.01, min_depth=2, dummies=False
    )
    c = res.cells
    u = (x - c.origin) / c.size
    two = np.nonzero(c.leaf & (c.count == 2))[0]
    assert two.size >= 14
    for cell in two:
        inside = np.all(np.minimum((u * 4).astype(int), 3) == c.coords()[cell], axis=1)
        assert c.relevant[cell] == np.nonzero(inside)[0].min()


def test_morton_face_neighbours_match_integer_coordinates():
    from jaxsimp._points._octree import _neighbour_codes, _spread

    rng = np.random.default_rng(7)
    level = 5
    g = np.r_[rng.integers(0, 32, (200, 3)), [[0, 0, 0], [31, 31, 31], [0, 31, 7]]]

    def code(h):
        return (
            (_spread(h[..., 0]) << np.uint64(2))
            | (_spread(h[..., 1]) << np.uint64(1))
            | _spread(h[..., 2])
        )

    nb, inside = _neighbour_codes(code(g), level)
    steps = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    want = g[:, None, :] + steps[None]
    ok = np.all((want >= 0) & (want < 32), axis=2)
    np.testing.assert_array_equal(inside, ok)
    np.testing.assert_array_equal(nb[ok], code(want[ok]))
