"""Rate–distortion optimised quantisation of the basis rows (`apca._search._rdoq_rows`) and the
search that uses it: the codes follow the decoder's closed-loop prediction, RDOQ lowers the
Lagrangian cost D + λ·R of the real codec-3 payload, and the search still lands on its target."""

import numpy as np
import pytest

import apca
import jaxsimp
from apca import _search
from apca._payloads import context_bases
from apca._prediction import mesh_levels, spatial_residual


def _grid(n):
    """Faces [2(n−1)², 3] of an n × n vertex grid."""
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    return np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)])


def _dead_zone(t, levels, theta):
    return _search._deadzone_levels(t, levels, theta, magnitudes=True)


def test_without_lambda_rdoq_is_rounding_in_the_prediction_loop():
    n = 12
    levels = mesh_levels(_grid(n), n * n)
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.normal(scale=2.0, size=(3, n * n)), axis=1)
    for w in (None, np.array([0, 2, 4])):  # the rows' extrapolation weights in quarters
        q0, mag = _search._deadzone_levels(t, levels, 0.0, magnitudes=True, w=w)
        q = _search._rdoq_rows(t, mag, levels, lam=0.0, w=w)
        np.testing.assert_array_equal(q, q0)
        # Each code is the decoder's prediction plus the rounded residual: within half a step
        # of t, and the magnitudes the pass reports are those of the integer residuals the
        # coder sees with each row's weight.
        assert np.abs(q - t).max() <= 0.5 + 1e-12
        for i, wi in enumerate([0, 0, 0] if w is None else w):
            r = np.zeros(n * n)
            r[levels.order] = spatial_residual(q[i].astype(np.int64)[:, None], levels, int(wi))[
                :, 0
            ]
            np.testing.assert_array_equal(np.abs(r), mag[:, i])


def test_rdoq_codes_sparse_detail_in_fewer_bits_at_a_bounded_error():
    # Gentle rows with isolated bumps of 0.65 steps: the dead zone (0.1) codes each bump as ±1;
    # in codec 3's quiet contexts a ±1 costs many bits, so RDOQ zeroes them for 0.3 step² each.
    n, lam = 24, _search.RDOQ_LAMBDA
    v = n * n
    levels = mesh_levels(_grid(n), v)
    rng = np.random.default_rng(1)
    xy = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(v, 2)
    smooth = 6.0 + 0.05 * xy[:, 0] + 0.03 * xy[:, 1]
    bumps = np.zeros(v)
    spots = rng.choice(v, size=v // 20, replace=False)
    bumps[spots] = 0.65 * rng.choice([-1.0, 1.0], size=spots.size)
    t = np.stack([smooth + bumps, np.round(smooth) - bumps])
    qd, mag = _dead_zone(t, levels, _search.RESIDUAL_DEADZONE)
    qr = _search._rdoq_rows(t, mag, levels, lam=lam)

    def cost(q):
        q = q.astype(np.int64)
        payload = context_bases([q], [np.zeros(len(q), np.int64)], [[0] * len(q)], t.T, levels)
        return float(((q - t) ** 2).sum()), 8.0 * len(payload)

    (d_dz, r_dz), (d_rd, r_rd) = cost(qd), cost(qr)
    changed = int(np.sum(qr != qd))
    assert r_rd < 0.9 * r_dz  # over 10 % fewer coded bits ...
    assert changed >= spots.size  # ... for every bump (both rows) ...
    # ... at a bounded error: a decision m → m − 1 is taken only where it adds less than
    # lam · (its bits) ≤ 1 step² (here 0.3 per bump, a little more where a child's prediction
    # moved with its parent), and no code is more than 1.5 steps from its value.
    assert d_dz < d_rd <= d_dz + 0.5 * changed
    assert np.abs(qr - t).max() < 1.5


@pytest.fixture(scope="module")
def clip():
    return jaxsimp.procedural_animation(n_frames=40, rings=24, segments=16, shear=0.1)


@pytest.mark.parametrize("target", [0.5, 0.1])
def test_search_lands_within_three_percent_of_the_kg_target(clip, target):
    frames, faces = clip
    data = apca.encode(frames, faces=faces, kg=target)
    kg = jaxsimp.kg_error(frames, apca.decode_frames(apca.decode(data)))
    assert 0.97 * target <= kg <= target


def test_rdoq_and_row_floors_beat_the_plain_search(clip, monkeypatch):
    frames, faces = clip
    new = apca.encode(frames, faces=faces, kg=0.5)
    for name, value in (
        ("RDOQ_LAMBDA", 0.0),
        ("LOOP_WEIGHTS", False),
        ("PRUNE_DEFAULT", 0.0),
        ("PRUNE", 0.0),
    ):
        monkeypatch.setattr(_search, name, value)
    old = apca.encode(frames, faces=faces, kg=0.5)
    assert len(new) < len(old)
