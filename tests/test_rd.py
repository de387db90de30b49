"""Format 1.1 stages: ANS blocks, integer prediction, the rate–distortion encoder, its targets."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import apca
import jaxsimp
from apca import _container, _prediction, _rans
from apca._container import pack, unpack

# ---- ANS blocks -------------------------------------------------------------------------------


def _round_trip(blocks):
    data = _rans.encode_blocks(blocks)
    out = _rans.decode_blocks(data, [np.size(b) for b in blocks], what="T", offset=0)
    assert len(out) == len(blocks)
    for o, b in zip(out, blocks):
        np.testing.assert_array_equal(o, np.ravel(b))
    return data


def test_blocks_round_trip_every_mode():
    rng = np.random.default_rng(1)
    blocks = [
        np.array([], np.int64),  # empty
        np.array([7, -(2**31), 2**31 - 1]),  # n ≤ 4: varints
        np.zeros(50, np.int64),  # L = 0
        np.rint(rng.laplace(0, 0.2, 3000)).astype(np.int64),  # mostly zeros
        np.rint(rng.laplace(0, 40, 3000)).astype(np.int64),
        np.r_[np.zeros(20, np.int64), 20000],  # L > 2^14: varints
        np.full(9, -1),
    ]
    _round_trip(blocks)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.lists(st.integers(-(2**31), 2**31 - 1), max_size=40), max_size=6),
    st.integers(0, 2**32 - 1),
)
def test_blocks_round_trip_random_streams(values, seed):
    rng = np.random.default_rng(seed)
    blocks = [np.array(v, np.int64) for v in values]
    blocks.append(
        np.rint(rng.laplace(0, rng.uniform(0.1, 100), rng.integers(5, 400))).astype(np.int64)
    )
    _round_trip(blocks)


def test_per_block_models_beat_zstd_on_blocks_of_different_scales():
    from apca._zstd_planes import encode_ints

    rng = np.random.default_rng(2)
    # Like basis rows: each block its own scale, from nearly all zeros to wide.
    blocks = [
        np.rint(rng.laplace(0, s, 3000)).astype(np.int64) for s in (0.05, 0.2, 0.8, 3.0, 12.0)
    ]
    assert len(_round_trip(blocks)) < 0.9 * len(encode_ints(np.concatenate(blocks)))


def test_decay_table_and_integer_frequencies_follow_the_spec():
    assert _rans.RHO == tuple(65536 - round(65536 * 2.0 ** (-j / 4)) for j in range(64))
    for j in (0, 5, 17, 40, 63):
        expect = []
        for m in range(1, 60):
            acc, r, e = 1 << 31, _rans.RHO[j] << 16, m - 1
            while e:
                if e & 1:
                    acc = acc * r >> 32
                r, e = r * r >> 32, e >> 1
            expect.append(max(1, acc))
        assert _rans.magnitudes(j, 59).tolist() == expect


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=200), st.lists(st.integers(0, 3000), max_size=5))
def test_hostile_block_payloads_raise_format_errors(data, sizes):
    try:
        out = _rans.decode_blocks(data, sizes, what="T", offset=0)
    except apca.ApcaFormatError:
        return
    assert [o.size for o in out] == sizes


# ---- prediction -------------------------------------------------------------------------------


def test_mesh_levels_and_prediction_on_a_hand_built_strip():
    # A strip 0-1-2-3 of triangles (0,1,2), (1,3,2): levels {0}, {1, 2}, {3}.
    faces = np.array([[0, 1, 2], [1, 3, 2]])
    lv = _prediction.mesh_levels(faces, 4)
    assert lv.order.tolist() == [0, 1, 2, 3] and lv.bounds.tolist() == [0, 1, 3, 4]
    q = np.array([[10], [13], [16], [20]])
    # w = 0: 1 and 2 predicted by 10; 3 by round((13 + 16) / 2) = 15 (⌊(58 + 2)/4⌋).
    np.testing.assert_array_equal(_prediction.spatial_residual(q, lv), [[10], [3], [6], [5]])
    # w = 4: π1(3) = 15, π2(3) = mean(π1(1), π1(2)) = 10, so 15 + (4·5 + 2)//4 = 20.
    np.testing.assert_array_equal(_prediction.spatial_residual(q, lv, 4)[3], [0])


@pytest.mark.parametrize("w", [0, 1, 2, 3, 4])
def test_spatial_prediction_round_trips_exactly(w):
    frames, faces = jaxsimp.procedural_animation(n_frames=3, rings=9, segments=7)
    faces = np.concatenate([faces, faces[:0] + 0])  # contiguous copy
    q = np.rint(frames.transpose(1, 0, 2).reshape(frames.shape[1], -1) * 1e4).astype(np.int64)
    lv = _prediction.mesh_levels(
        faces, frames.shape[1] + 2
    )  # two isolated vertices are their own seeds
    q = np.vstack([q, [[5] * q.shape[1], [-7] * q.shape[1]]])
    r = _prediction.spatial_residual(q, lv, w)
    np.testing.assert_array_equal(_prediction.spatial_reconstruct(r, lv, w), q)
    assert np.abs(r[lv.bounds[1] :]).mean() < 0.2 * np.abs(q).mean()


def test_spatial_residuals_equal_one_weight_at_a_time():
    frames, faces = jaxsimp.procedural_animation(n_frames=3, rings=9, segments=7)
    lv = _prediction.mesh_levels(faces, frames.shape[1])
    q = np.rint(frames.transpose(1, 0, 2).reshape(frames.shape[1], -1) * 1e4).astype(np.int64)
    together = _prediction.spatial_residuals(q, lv, range(5))
    for w in range(5):
        np.testing.assert_array_equal(together[w], _prediction.spatial_residual(q, lv, w))


def test_morton_order_is_a_permutation_grouping_nearby_points():
    pts = np.random.default_rng(4).uniform(size=(500, 3))
    order = _prediction.morton_order(pts)
    assert sorted(order.tolist()) == list(range(500))
    steps = np.linalg.norm(np.diff(pts[order], axis=0), axis=1)
    assert steps.mean() < 0.5 * np.linalg.norm(np.diff(pts, axis=0), axis=1).mean()


# ---- encoder targets and format 1.1 --------------------------------------------------------


@pytest.fixture(scope="module")
def clip():
    return jaxsimp.procedural_animation(n_frames=30, rings=14, segments=10, shear=0.1)


def _decoded(data):
    return apca.decode_frames(apca.decode(data))


@pytest.mark.parametrize("target", [1.0, 0.5, 0.1])
def test_kg_target_is_met_and_not_needlessly_below(clip, target):
    frames, faces = clip
    kg = jaxsimp.kg_error(frames, _decoded(apca.encode(frames, faces=faces, kg=target)))
    assert 0.85 * target <= kg <= target


def test_max_error_bounds_every_vertex(clip):
    frames, faces = clip
    diag = jaxsimp.bbox_diagonal(frames)
    for bound in (0.01, 0.002):
        dist = np.linalg.norm(
            _decoded(apca.encode(frames, faces=faces, max_error=bound)) - frames, axis=-1
        )
        assert bound * 0.5 * diag <= dist.max() <= bound * diag


def test_bpvf_budget_is_kept_and_spent(clip):
    frames, faces = clip
    f, v = frames.shape[:2]
    errors = []
    for budget in (3.0, 6.0):
        data = apca.encode(frames, faces=faces, bpvf=budget)
        assert 0.9 * budget <= 8 * len(data) / (f * v) <= budget
        errors.append(jaxsimp.kg_error(frames, _decoded(data)))
    assert errors[1] < errors[0]


def test_search_notes_every_candidate_and_codes_the_chosen_file_once(clip, monkeypatch):
    from apca import _search

    frames, faces = clip
    plain = apca.encode(frames, faces=faces, bpvf=3.0)
    codings, notes = [], []
    real = _search._coded
    monkeypatch.setattr(_search, "_coded", lambda *a: codings.append(1) or real(*a))
    assert apca.encode(frames, faces=faces, bpvf=3.0, note=notes.append) == plain
    coded_steps = [n for n in notes if "coded step" in n]
    assert coded_steps and all(n.startswith(("similarity track: ", "no track: ")) for n in notes)
    tracks = len({n.split(":")[0] for n in notes})
    assert sum("about" in n for n in notes) == tracks * _search._BISECTIONS
    # One coding per coded step and one per track for the framing overhead: the chosen file
    # is not coded a second time.
    assert len(codings) == len(coded_steps) + tracks
    kg_notes = []
    apca.encode(frames, faces=faces, kg=0.5, note=kg_notes.append)
    assert kg_notes and all("of the target" in n for n in kg_notes)


def test_rd_file_is_version_1_1_and_needs_its_faces(clip):
    frames, faces = clip
    data = apca.encode(frames, faces=faces, kg=0.5)
    minor, chunks = unpack(data)
    assert minor == 1
    np.testing.assert_array_equal(apca.decode(data).faces, faces)
    info = apca.info(data)
    assert info["version"] == "1.1" and {c["type"]: c["required"] for c in info["chunks"]}["FACES"]
    without = pack([c for c in chunks if c.type != _container.FACES])
    with pytest.raises(apca.ApcaFormatError):
        apca.decode(without)


def test_rd_encode_is_deterministic_and_beats_fixed_precision(clip):
    frames, faces = clip
    a = apca.encode(frames, faces=faces, kg=0.3)
    assert a == apca.encode(frames.copy(), faces=faces.copy(), kg=0.3)
    no_faces = apca.encode(frames, kg=0.3)  # Morton-order prediction
    assert jaxsimp.kg_error(frames, _decoded(no_faces)) <= 0.3
    n = min(frames.shape[:2])
    fixed = apca.encode(frames, faces=faces, bases=(n, n, n), bits=12)
    assert len(a) < len(fixed)


def test_similarity_track_wins_under_global_motion():
    frames, faces = jaxsimp.procedural_animation(
        n_frames=40, rings=12, segments=10, rigid_motion=False
    )
    # A large rotation about y with a growing scale: costly for the PCA, free for the track.
    t = np.linspace(0, 1, len(frames))[:, None, None]
    c, s = np.cos(3 * t), np.sin(3 * t)
    rotated = np.concatenate(
        [
            c * frames[..., :1] + s * frames[..., 2:],
            frames[..., 1:2],
            -s * frames[..., :1] + c * frames[..., 2:],
        ],
        -1,
    )
    frames = ((1 + t) * rotated + 2 * t).astype(np.float32)
    with_track = apca.encode(frames, faces=faces, kg=0.3)
    assert apca.decode(with_track).params["affine"] == "similarity"
    assert len(with_track) < len(apca.encode(frames, faces=faces, kg=0.3, affine=False))


def test_every_truncation_and_flip_of_a_1_1_file_is_refused():
    frames, faces = jaxsimp.procedural_animation(n_frames=4, rings=4, segments=4)
    data = apca.encode(frames, faces=faces, kg=1.0)
    for n in range(len(data)):
        with pytest.raises(apca.ApcaFormatError):
            apca.decode(data[:n])
    for i in range(0, len(data), 7):
        bad = bytearray(data)
        bad[i] ^= 0x10
        with pytest.raises(apca.ApcaError):
            apca.decode(bytes(bad))


def test_bad_targets_name_the_value(clip):
    frames, _ = clip
    with pytest.raises(ValueError, match="bpvf"):
        apca.encode(frames, bpvf=-1.0)
    with pytest.raises(ValueError, match="at most one of"):
        apca.encode(frames, kg=0.5, max_error=0.01)


def test_spatial_reconstruct_rows_inverts_each_rows_weight():
    frames, faces = jaxsimp.procedural_animation(n_frames=4, rings=5, segments=6)
    lv = _prediction.mesh_levels(faces, frames.shape[1])
    q = np.random.default_rng(2).integers(-500, 500, (frames.shape[1], 7))
    weights = [0, 1, 2, 3, 4, 4, 0]
    rows = np.stack(
        [_prediction.spatial_residual(q[:, [i]], lv, w)[:, 0] for i, w in enumerate(weights)]
    )
    np.testing.assert_array_equal(_prediction.spatial_reconstruct_rows(rows, lv, weights), q.T)
