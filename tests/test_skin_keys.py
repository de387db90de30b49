"""Format 1.6's keyframed joint tracks (spec/apca.md §5.4, §6.7): the Catmull-Rom values of a
hand-computed case bit for bit, the encoder's keyed files round trip within their target and
decode to the codes' skin exactly, the residual blocks split per component, and bad key
spacings are refused."""

import msgpack
import numpy as np
import pytest

import apca
from apca import _container, _encode, _skin_codec
from apca._errors import ApcaFormatError


@pytest.fixture(scope="module")
def biped():
    from jaxsimp.internal import skinned_character

    return skinned_character(n_frames=24, n_joints=8, n_vertices=160)


def test_key_frames_end_on_the_last_frame():
    assert _skin_codec.key_frames(9, 4).tolist() == [0, 4, 8]
    assert _skin_codec.key_frames(10, 4).tolist() == [0, 4, 8, 9]
    assert _skin_codec.key_frames(12, 3).tolist() == [0, 3, 6, 9, 11]
    assert _skin_codec.key_frames(5, 1).tolist() == [0, 1, 2, 3, 4]
    assert _skin_codec.key_frames(1, 3).tolist() == [0]


def test_interpolation_matches_a_hand_computed_case():
    # Keys 0, 4, 8 (s = 4, F = 9) with codes 0, 8, 4, extended to x_−1 = 2·0 − 8 = −8 and
    # x_3 = 2·4 − 8 = 0; by hand from §5.4's weights, u = 1/4:
    # a = (−0.0703125, 0.8671875, 0.2265625, −0.0234375), u = 1/2: (−1, 9, 9, −1)/16, u = 3/4:
    # the first reversed; the first interval of keys (−8, 0, 8, 4), the second of (0, 8, 4, 0):
    # all dyadic, so exact.
    got = _skin_codec.interpolate_keys(np.array([[0], [8], [4]]), 9, 4)[:, 0]
    assert got.tolist() == [0.0, 2.28125, 4.75, 6.84375, 8.0, 7.84375, 6.75, 5.28125, 4.0]
    # Two keys: a straight line.
    line = _skin_codec.interpolate_keys(np.array([[0], [8]]), 5, 4)[:, 0]
    assert line.tolist() == [0.0, 2.0, 4.0, 6.0, 8.0]
    # The same as the dense matrix the encoder fits with, and exactly the codes at the keys.
    codes = np.array([[3, -7], [11, 2], [-5, 9], [6, 6]], np.int64)
    values = _skin_codec.interpolate_keys(codes, 10, 3)
    np.testing.assert_allclose(values, _skin_codec.key_matrix(10, 3) @ codes, atol=1e-12)
    assert values[[0, 3, 6, 9]].tolist() == codes.tolist()


def test_order_3_residuals_invert():
    q = np.array([[4], [9], [-3], [17], [2], [2], [30]], np.int64)
    r = _skin_codec._time_residual(q, 3)
    assert r[:2, 0].tolist() == [5, -17]  # q1 − q0; q2 − 2 q1 + q0
    assert r[2, 0] == 17 - (3 * (-3 - 9) + 4)
    np.testing.assert_array_equal(_skin_codec._time_reconstruct(q[0], r, 3), q)
    codes = _skin_codec.closed_loop_codes(q.astype(np.float64), 3, 0.0)
    np.testing.assert_array_equal(codes, q)


def test_keyed_file_round_trips(biped, monkeypatch):
    import jaxsimp

    c = biped
    monkeypatch.setattr(_encode, "SKIN_KEYS", (3,))
    data = apca.encode(c.frames, faces=c.faces, kg=0.5, skin=c)
    info = apca.info(data)
    assert info["version"] == "1.6" and info["skin"]["keys"] == 3 and info["skin"]["tree"]
    rec = apca.decode(data)
    assert rec.skin.rotations.shape == (24, 8, 4)
    assert jaxsimp.animation_errors(c.frames, apca.decode_frames(rec))["kg"] <= 0.5
    # The decoder's skin is the codes' (the encoder measured its residual against it).
    coded = _skin_codec.quantise_skin(c, n_frames=24, error=2e-3, keys=3)
    assert coded.keys == 3 and coded.rotations.shape == (9, 8, 3)  # keys 0, 3, …, 21, 23
    payloads = coded.payloads(2)
    head = {"V": len(c.rest), "skin": coded.head()}
    skin = _skin_codec.unpack_skin(
        {k: (v, 0) for k, v in payloads.items()}, head, n_frames=24, skew=False
    )
    want = coded.skin()
    np.testing.assert_array_equal(skin.rotations, want.rotations)
    np.testing.assert_array_equal(skin.translations, want.translations)
    # Six residual blocks of B(n − 1) codes, one per kind and component.
    blocks = _skin_codec.joint_blocks(
        coded.pivots,
        coded.rotations,
        coded.translations,
        coded.order,
        coded.parents,
        coded.hinges,
        split=True,
    )
    assert [b.size for b in blocks[-6:]] == [8 * 8] * 6


def test_keys_track_a_smooth_motion_within_their_steps(biped):
    # Keys every 2 frames of a smooth walk: the decoded local turns stay within a few steps
    # of the per-frame codes (interpolation and quantisation error together).
    c = biped
    dense = _skin_codec.quantise_skin(c, n_frames=24, error=2e-3, keys=1)
    keyed = _skin_codec.quantise_skin(c, n_frames=24, error=2e-3, keys=2)
    a, b = dense.skin(), keyed.skin()
    gap = np.abs(a.rotations - b.rotations).max()
    assert gap < 40 * dense.rot_step
    assert len(keyed.payloads(2)["JOINTS"]) < len(dense.payloads(2)["JOINTS"])


def _head(biped):
    data = apca.encode(biped.frames[:8], faces=biped.faces, bases=(1, 1, 1), skin=False)
    head = msgpack.unpackb(_container.unpack(data)[1][0].payload)
    head["entropy"], head["predict"], head["predict_w"] = 2, 0, 0
    head["skin"] = {"B": 3, "K": 2, "q": 8, "rot": 0.5, "trans": 0.5, "order": 1, "tree": 2}
    return head


@pytest.mark.parametrize(
    ("skin", "match"),
    [
        ({"keys": 0}, r"skin.keys: expected a key spacing in \[1, 7\]"),
        ({"keys": 8}, r"skin.keys: expected a key spacing in \[1, 7\] \(F − 1\), got 8"),
        ({"keys": 2.0}, "skin.keys: expected a key spacing"),
        ({"keys": 2, "tree": None}, "skin.keys needs skin.tree"),
        ({"order": 3}, r"skin.order: expected an integer in \[1, 2\], got 3"),
        ({"keys": 2, "order": 4}, r"skin.order: expected an integer in \[1, 3\], got 4"),
    ],
)
def test_head_refuses_bad_key_spacings(biped, skin, match):
    head = _head(biped)
    fields = {k: v for k, v in {**head["skin"], **skin}.items() if v is not None}
    with pytest.raises(ApcaFormatError, match=match):
        _container.parse_head(msgpack.packb({**head, "skin": fields}), 0)


def test_head_takes_good_key_spacings(biped):
    head = _head(biped)
    for keys in (1, 2, 7):
        for order in (1, 2, 3):
            skin = {**head["skin"], "keys": keys, "order": order}
            assert _container.parse_head(msgpack.packb({**head, "skin": skin}), 0)["skin"] == skin


def test_keys_in_a_1_5_file_are_refused(biped, monkeypatch):
    c = biped
    monkeypatch.setattr(_encode, "SKIN_KEYS", (2,))
    minor, chunks = _container.unpack(apca.encode(c.frames, faces=c.faces, kg=0.5, skin=c))
    assert minor == 6
    with pytest.raises(ApcaFormatError, match="skin.keys needs format 1.6, the file says 1.5"):
        apca.decode(_container.pack(chunks, minor=5))


def test_keyed_layout_stores_parents_along_chains_and_refuses_a_late_parent(biped):
    c = biped
    coded = _skin_codec.quantise_skin(c, n_frames=24, error=2e-3, keys=2)
    blocks = coded.payloads(2)
    first = _skin_codec.joint_blocks(
        coded.pivots,
        coded.rotations,
        coded.translations,
        coded.order,
        coded.parents,
        coded.hinges,
        split=True,
    )
    # (b − 1) − π: 0 wherever a bone follows its parent; hinge frames as y, z codes (2B).
    np.testing.assert_array_equal(first[0], np.arange(8) - 1 - coded.parents)
    assert (first[0][1:6] == 0).all() and first[2].shape == (8, 2)
    bad = coded.parents.copy()
    bad[3] = 5
    broken = _skin_codec.CodedSkin(**{**coded.__dict__, "parents": bad}).payloads(2)
    head = {"V": len(c.rest), "skin": coded.head()}
    with pytest.raises(ApcaFormatError, match="bone 3's parent 5"):
        _skin_codec.unpack_skin(
            {"SKIN": (blocks["SKIN"], 0), "JOINTS": (broken["JOINTS"], 0)},
            head,
            n_frames=24,
            skew=False,
        )
