"""Format 1.5's joint hierarchy (spec/apca.md §5.3, §6.7): local tracks composed root to leaf
match a NumPy reference, the closed-loop quantiser keeps every bone within its own steps however
deep the chain, damaged parents are refused, and a skin without parents keeps the 1.4 bytes."""

import numpy as np
import pytest

import apca
from apca import _skin_codec
from apca._errors import ApcaFormatError


@pytest.fixture(scope="module")
def chain():
    """A biped with an 8-joint tail chain behind the pelvis (28 joints, depth 8)."""
    from jaxsimp.internal import skinned_character

    return skinned_character(n_frames=16, n_joints=28, n_vertices=280)


def _axis_angle(axis, angle):
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def test_tree_composition_matches_a_matrix_reference():
    """World transforms of hand-made local tracks: R_b = R_parent L_b and p_b = p_parent +
    R_parent ((c_b − c_parent) + d_b), as 4 × 4 matrices, against the decoder's quaternions."""
    rng = np.random.default_rng(3)
    parents = np.array([-1, 0, 1, 0, 3, 4, -1])
    f, b = 4, len(parents)
    local = rng.uniform(-0.4, 0.4, (f, b, 3))  # modified Rodrigues parameters
    disp = rng.normal(scale=0.1, size=(f, b, 3))
    pivots = rng.normal(size=(b, 3))
    world, where = _skin_codec.tree_world(parents, local, disp, pivots)
    for t in range(f):
        mats = []
        for j, p in enumerate(parents):
            n = float(local[t, j] @ local[t, j])
            theta = 4.0 * np.arctan(np.sqrt(n))  # |p| = tan(θ/4)
            lr = _axis_angle(local[t, j], theta) if n else np.eye(3)
            m = np.eye(4)
            m[:3, :3] = lr
            m[:3, 3] = pivots[j] + disp[t, j] if p < 0 else pivots[j] - pivots[p] + disp[t, j]
            mats.append(m if p < 0 else mats[p] @ m)
            np.testing.assert_allclose(
                apca.quaternion_matrices(world[t, j]), mats[j][:3, :3], atol=1e-12
            )
            np.testing.assert_allclose(where[t, j], mats[j][:3, 3], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(world, axis=-1), 1.0, atol=1e-14)


def test_closed_loop_error_stays_within_each_bones_steps(chain):
    c = chain
    coded = _skin_codec.quantise_skin(c, n_frames=len(c.frames), error=1e-3)
    # Every joint of the character is a hinge: the encoder codes its turns in hinge frames.
    assert coded.parents is not None and coded.head()["tree"] == 2
    skin = coded.skin()
    want = apca.quaternion_matrices(_skin_codec.matrix_quaternions(c.rotations))
    got = apca.quaternion_matrices(skin.rotations)
    # The angle of R̂ᵀR per bone and frame: each bone's local x code is within 0.75 steps of
    # its target against the decoded parent, y and z within 0.5 + OFF_AXIS_DEADZONE, and a
    # code step turns by about 4 steps (θ ≈ 4|p|).
    cos = np.clip((np.trace(np.swapaxes(got, -1, -2) @ want, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    angle = np.arccos(cos)
    off = 0.5 + _skin_codec.OFF_AXIS_DEADZONE
    bound = 4 * np.sqrt(0.75**2 + 2 * off**2) * coded.rot_step + 1e-9
    # One bound for every bone, however deep: error does not add up down the chain.
    depth = np.zeros(len(c.parents), int)
    for j, p in enumerate(c.parents):
        depth[j] = 0 if p < 0 else depth[p] + 1
    assert depth.max() >= 8
    assert angle.max() <= bound
    # Pivot positions: a root's within 0.75 displacement steps per axis, a child's within its
    # dead zone's 0.5 + CHILD_DEADZONE steps of where its decoded parent carries it.
    piv = skin.pivots
    target = np.einsum("fbij,bj->fbi", np.asarray(c.rotations, np.float64), piv) + c.translations
    moved = np.einsum("fbij,bj->fbi", got, piv) + skin.translations
    gap = np.linalg.norm(moved - target, axis=-1)
    root = c.parents < 0
    assert gap[:, root].max() <= 0.75 * np.sqrt(3) * coded.trans_step + 1e-6  # float32 inputs
    child = (0.5 + _skin_codec.CHILD_DEADZONE) * np.sqrt(3) * coded.trans_step
    assert gap[:, ~root].max() <= child + 1e-6


def test_hinge_frames_leave_one_varying_code_per_hinge(chain):
    c = chain
    coded = _skin_codec.quantise_skin(c, n_frames=len(c.frames), error=1e-3)
    assert coded.hinges is not None and np.count_nonzero(coded.hinges) > len(c.parents)
    # A turn about a fixed axis in its hinge frame: the x code carries the angle, y and z codes
    # change only where the decoded parent's error reaches them (closed loop).
    moves = np.abs(np.diff(coded.rotations, axis=0)).sum((0, 1))
    assert moves[0] > 5 * max(moves[1], moves[2])
    # The decoder's composition of hinge frames: P' = A_b P with A_b = R(l(h · rot)).
    head = coded.head()
    got = coded.skin()
    turned = np.einsum(
        "bij,fbj->fbi",
        _skin_codec.hinge_turns(coded.hinges, head["rot"]),
        coded.rotations * head["rot"],
    )
    plain = _skin_codec.tree_from_codes(
        coded.indices,
        coded.weights,
        turned / head["rot"],
        coded.translations,
        coded.pivots,
        coded.parents,
        head,
    )
    np.testing.assert_allclose(got.rotations, plain.rotations, atol=1e-13)
    np.testing.assert_allclose(got.translations, plain.translations, atol=1e-13)


def test_hierarchy_file_round_trips_and_is_smaller(chain):
    import jaxsimp

    c = chain
    data = apca.encode(c.frames, faces=c.faces, kg=0.5, skin=c)
    info = apca.info(data)
    assert info["version"] in ("1.5", "1.6") and info["skin"]["tree"] == 2
    rec = apca.decode(data)
    np.testing.assert_array_equal(rec.skin.parents, c.parents)
    assert jaxsimp.animation_errors(c.frames, apca.decode_frames(rec))["kg"] <= 0.5
    # The same skin without its hierarchy: world tracks (1.4) or, where the search finds them
    # smaller, blend shapes; either way a larger file without a tree.
    flat = type("Flat", (), {n: getattr(c, n) for n in ("rest", "indices", "weights")})()
    flat.rotations, flat.translations = c.rotations, c.translations
    world = apca.encode(c.frames, faces=c.faces, kg=0.5, skin=flat)
    assert apca.info(world)["version"] in ("1.1", "1.2", "1.3", "1.4")
    assert "tree" not in (apca.info(world).get("skin") or {})
    assert len(data) < len(world)


def test_decoder_refuses_a_parent_after_its_child(chain):
    c = chain
    coded = _skin_codec.quantise_skin(c, n_frames=len(c.frames), error=1e-3)
    payloads = coded.payloads(2)
    bad = coded.parents.copy()
    bad[3] = 5
    broken = _skin_codec.CodedSkin(**{**coded.__dict__, "parents": bad}).payloads(2)
    head = {"V": len(c.rest), "skin": coded.head()}
    both = {k: (v, 100) for k, v in payloads.items()}
    skin = _skin_codec.unpack_skin(both, head, n_frames=len(c.frames), skew=False)
    np.testing.assert_array_equal(skin.rotations, coded.skin().rotations)
    np.testing.assert_array_equal(skin.translations, coded.skin().translations)
    with pytest.raises(ApcaFormatError, match="bone 3's parent 5"):
        _skin_codec.unpack_skin(
            {**both, "JOINTS": (broken["JOINTS"], 100)},
            head,
            n_frames=len(c.frames),
            skew=False,
        )


def test_skin_rejects_bad_parents():
    kw = dict(
        indices=np.zeros((2, 1), np.int32),
        weights=np.ones((2, 1)),
        rotations=np.ones((1, 3, 4)),
        translations=np.zeros((1, 3, 3)),
    )
    assert apca.Skin(**kw, parents=np.array([-1, 0, 1])).parents is not None
    with pytest.raises(ValueError, match="parent"):
        apca.Skin(**kw, parents=np.array([-1, 2, 0]))


def test_usd_authors_the_tree_and_keeps_it(tmp_path):
    """to_usd writes the hierarchy as UsdSkel joint paths with local tracks: UsdSkel's bake
    reproduces the decoder, and read_usd_skinning gives the parents back (--skin keep)."""
    pytest.importorskip("pxr")
    import jaxsimp
    from jaxsimp.internal import skinned_character

    c = skinned_character(n_frames=12, n_joints=8, n_vertices=160)
    rec = apca.decode(apca.encode(c.frames, faces=c.faces, kg=0.5, skin=c))
    assert rec.skin.parents is not None
    path = tmp_path / "tree.usdc"
    apca.to_usd(rec, path)
    want = apca.decode_frames(rec)
    baked = apca.read_usd_animation(path).frames
    assert np.abs(baked - want).max() <= 1e-5 * jaxsimp.bbox_diagonal(want)
    skin = apca.read_usd_skinning(path)
    np.testing.assert_array_equal(skin.parents, c.parents)
    assert skin.joints[2] == "joint_000/joint_001/joint_002"


def test_hierarchy_head_is_compact(chain):
    import msgpack

    from apca import _container

    c = chain
    data = apca.encode(c.frames, faces=c.faces, kg=0.5, skin=c)
    chunks = {ch.type: ch for ch in _container.unpack(data)[1]}
    head = chunks[_container.HEAD].payload
    fields = msgpack.unpackb(head)
    # No track: steps.lin and .trans are implied (1.5); every float float 32 where exact.
    assert "lin" not in fields["steps"] and "trans" not in fields["steps"]
    assert head.count(b"\xcb") == 0 and head.count(b"\xca") >= 8
    assert apca.info(data)["version"] in ("1.5", "1.6")
    value = {"a": [0.5, 0.1, 2.0**-30], "b": {"c": 1e300, "d": 3}, "e": "x", "f": True}
    packed = _container.pack_shortest(value)
    assert msgpack.unpackb(packed) == value
    assert packed.count(b"\xca") == 2 and packed.count(b"\xcb") == 2


def test_head_refuses_an_unknown_tree(chain):
    import msgpack

    from apca import _container

    c = chain
    data = apca.encode(c.frames[:8], faces=c.faces, bases=(1, 1, 1), skin=False)
    head = msgpack.unpackb(_container.unpack(data)[1][0].payload)
    head["entropy"], head["predict"], head["predict_w"] = 2, 0, 0
    head["skin"] = {"B": 3, "K": 2, "q": 8, "rot": 0.5, "trans": 0.5, "order": 1}
    for tree in (1, 2):
        _container.parse_head(msgpack.packb({**head, "skin": {**head["skin"], "tree": tree}}), 0)
    with pytest.raises(ApcaFormatError, match="skin.tree: expected 1 or 2, got 3"):
        _container.parse_head(msgpack.packb({**head, "skin": {**head["skin"], "tree": 3}}), 0)
