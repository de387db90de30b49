"""The skinned mode of format 1.4 (spec/apca.md §5.2, §6.7): the skin's codes round trip, the
encoder meets its target and never writes a larger file than blend shapes, older decoders
refuse the version, and damaged skin chunks are refused with their offset."""

import json
import pathlib

import msgpack
import numpy as np
import pytest

import apca
from apca import _container, _skin_codec
from apca._cli import main
from apca._container import Chunk, Envelope, file_bytes, pack, unpack
from apca._payloads import pack_streams

VECTORS = pathlib.Path(__file__).parents[1] / "spec" / "vectors"


@pytest.fixture(scope="module")
def character():
    from jaxsimp.internal import skinned_character

    return skinned_character(n_frames=20, n_joints=6, n_vertices=120)


def _hand_skin(seed=0, *, v=40, f=9, b=5, k=3):
    """A skinning with random weights (some rows with a zero weight), unit quaternions that turn
    by up to 0.1 rad per frame, and translations: what `quantise_skin` takes."""
    rng = np.random.default_rng(seed)
    indices = np.stack([rng.choice(b, k, replace=False) for _ in range(v)])
    weights = rng.random((v, k))
    weights[::4, -1] = 0.0
    weights /= weights.sum(1, keepdims=True)
    axis = rng.normal(size=(b, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = 0.1 * np.arange(f)[:, None] * rng.uniform(0.5, 1.5, b)
    quats = np.concatenate(
        [np.cos(angle / 2)[..., None], np.sin(angle / 2)[..., None] * axis[None]], -1
    )
    quats[1::2] *= -1.0  # the sign of a quaternion is free: the encoder makes it continuous
    translations = 0.05 * np.cumsum(rng.normal(size=(f, b, 3)), 0)
    rest = rng.normal(size=(v, 3))
    return type(
        "Skinning",
        (),
        dict(
            rest=rest,
            indices=indices,
            weights=weights,
            rotations=quats,
            translations=translations,
        ),
    )()


def _skinned_file(coded: _skin_codec.CodedSkin, *, v: int, f: int, entropy: int = 2) -> bytes:
    """A format-1.4 file holding `coded` over a zero-basis model (mean only)."""
    q_mean = np.arange(3 * v, dtype=np.int64).reshape(v, 3)
    empty = [np.zeros((0, v), np.int64)] * 3
    streams = pack_streams(
        q_mean,
        empty,
        [np.zeros(0, np.int64)] * 3,
        [np.zeros((f, 0), np.int64)] * 3,
        None,
        None,
        0,
        [np.zeros(0, np.int64)] * 3,
        entropy=entropy,
    )
    streams.update(coded.payloads(entropy))
    steps = {"mean": 0.01, "bases": [1.0] * 3, "coeffs": [1.0] * 3, "lin": 0.0, "trans": 0.0}
    return file_bytes(
        Envelope(fps=24.0),
        streams=streams,
        n_frames=f,
        n_vertices=v,
        ks=[0, 0, 0],
        affine=False,
        entropy=entropy,
        steps=steps,
        params={},
        predict=0,
        predict_w=0,
        skin=coded.head(),
    )


@pytest.mark.parametrize("deadzone", [0.0, _skin_codec.TRACK_DEADZONE])
def test_skin_codes_round_trip_within_half_a_step(deadzone):
    """Tracks within half a step (plus the encoder's dead zone on their time residuals). Codec
    3's model words: the skin_corrective vector and the character's encodes."""
    s = _hand_skin()
    coded = _skin_codec.quantise_skin(s, n_frames=9, error=1e-3, deadzone=deadzone)
    bound = 0.5 + deadzone
    assert (coded.weights.sum(1) == 1 << coded.bits).all()
    rec = apca.decode(_skinned_file(coded, v=40, f=9))
    assert apca.info(_skinned_file(coded, v=40, f=9))["version"] == "1.4"
    skin = rec.skin
    np.testing.assert_array_equal(skin.weights.sum(1), 1.0)  # exactly: q-bit codes / 2^q
    want = coded.skin()
    for name in ("indices", "weights", "rotations", "translations"):
        np.testing.assert_array_equal(getattr(skin, name), getattr(want, name))
    # The same bones with the same weights (slots reordered, zero-weight slots free).
    dense = np.zeros((40, 5))
    np.add.at(dense, (np.arange(40)[:, None], skin.indices), skin.weights)
    truth = np.zeros((40, 5))
    np.add.at(truth, (np.arange(40)[:, None], s.indices), s.weights)
    assert np.abs(dense - truth).max() <= 0.5 * 2.0**-coded.bits * 3
    # Quaternions within half a step of the input's, once its signs are made continuous.
    q = _skin_codec.continuous_signs(s.rotations)
    assert np.abs(skin.rotations - q).max() <= bound * coded.rot_step + 1e-15
    assert (np.einsum("fbi,fbi->fb", skin.rotations[1:], skin.rotations[:-1]) > 0).all()
    # Each bone maps its pivot c to R c + τ: within half a step of where the input maps it.
    c = coded.pivots * coded.trans_step
    got = np.einsum("fbij,bj->fbi", apca.quaternion_matrices(skin.rotations), c)
    got += skin.translations
    r = apca.quaternion_matrices(q)
    exact = np.einsum("fbij,bj->fbi", r, c) + s.translations
    assert np.abs(got - exact).max() <= bound * coded.trans_step + 1e-12


def test_largest_remainder_weights_sum_exactly():
    w = np.array([[1 / 3, 1 / 3, 1 / 3], [0.5, 0.25, 0.25], [0.7, 0.2, 0.1], [0.0, 0.0, 0.0]])
    idx, codes = _skin_codec.quantise_weights(np.array([[2, 0, 1]] * 4), w, 4)
    assert codes.sum(1).tolist() == [16, 16, 16, 16]
    # 16/3 = 5.33 each: floors 5, 5, 5 and one more for the tied input slot 0 (bone 2); the
    # used slots then go in bone order.
    assert codes[0].tolist() == [5, 5, 6] and idx[0].tolist() == [0, 1, 2]
    assert sorted(codes[2].tolist()) == [2, 3, 11]


def test_skinned_encode_meets_the_target_and_never_loses(character):
    import jaxsimp

    c = character
    blend = apca.encode(c.frames, faces=c.faces, kg=0.1, skin=False)
    data = apca.encode(c.frames, faces=c.faces, kg=0.1, skin=c)
    info = apca.info(data)
    assert len(data) <= len(blend)
    assert info["version"] in ("1.5", "1.6") and info["skin"]["B"] == 6 and not info["affine"]
    assert info["skin"]["tree"] == 2  # the character's hinges: local tracks in hinge frames (1.5)
    rec = apca.decode(data)
    errors = jaxsimp.animation_errors(c.frames, apca.decode_frames(rec))
    assert errors["kg"] <= 0.1
    # The JAX decoder agrees with the NumPy one on the skinned file.
    got = np.asarray(apca.jax_frames(rec))
    assert np.abs(got - apca.decode_frames(rec)).max() <= 1e-5 * jaxsimp.bbox_diagonal(c.frames)
    # Vertex reordering permutes the skin's rows with the vertices.
    data = apca.encode(c.frames, faces=c.faces, kg=0.1, skin=c, reorder=True)
    assert apca.info(data)["reordered"] and apca.info(data)["skin"] is not None
    order = apca.traversal_order(c.faces, c.frames.shape[1])
    errors = jaxsimp.animation_errors(c.frames[:, order], apca.decode_frames(apca.decode(data)))
    assert errors["kg"] <= 0.1


def test_a_skin_loses_where_it_does_not_fit(character):
    """A skin that explains nothing (every vertex on one still bone): blend shapes are kept."""
    c = character
    f, b = c.rotations.shape[:2]
    still = type(
        "Still",
        (),
        dict(
            rest=c.rest,
            indices=np.zeros_like(c.indices),
            weights=np.eye(c.indices.shape[1])[np.zeros(len(c.rest), int)],
            rotations=np.broadcast_to(np.eye(3), (f, b, 3, 3)),
            translations=np.zeros((f, b, 3)),
        ),
    )()
    data = apca.encode(c.frames, faces=c.faces, kg=0.5, skin=still)
    assert apca.info(data)["skin"] is None
    assert data == apca.encode(c.frames, faces=c.faces, kg=0.5, skin=False)


def test_skin_option_misuse_names_the_argument(character):
    c = character
    with pytest.raises(ValueError, match="skin needs a quality or size target"):
        apca.encode(c.frames, bases=(1, 1, 1), skin=c)
    with pytest.raises(ValueError, match="skin must be"):
        apca.encode(c.frames, skin="many")
    with pytest.raises(ValueError, match="rest"):
        apca.encode(c.frames, skin=_hand_skin())  # 40 vertices, not the clip's
    with pytest.raises(ValueError, match="skinned"):
        apca.pad_records([apca.decode(_skinned_file(_coded(), v=40, f=9))])


def _coded():
    return _skin_codec.quantise_skin(_hand_skin(), n_frames=9, error=1e-3)


def test_a_1_3_decoder_refuses_1_4_by_version(monkeypatch):
    data = _skinned_file(_coded(), v=40, f=9)
    monkeypatch.setattr(_container, "MINOR", 3)
    for ctype in (_container.SKIN, _container.JOINTS):
        monkeypatch.delitem(_container.CHUNK_NAMES, ctype)
    with pytest.raises(apca.ApcaVersionError, match=r"1\.4.*1\.3"):
        apca.decode(data)


def _repacked(data: bytes, edit) -> bytes:
    minor, chunks = unpack(data)
    return pack(edit(chunks), minor=minor)


def test_damaged_skin_chunks_are_refused_with_their_offset():
    good = _coded()
    data = _skinned_file(good, v=40, f=9)
    skin_at = next(c.offset for c in unpack(data)[1] if c.type == _container.SKIN)
    bad_bone = dataclass_replace(good, indices=np.where(good.indices == 4, 5, good.indices))
    with pytest.raises(apca.ApcaFormatError, match=rf"at byte {skin_at}: SKIN: bone indices"):
        apca.decode(_skinned_file(bad_bone, v=40, f=9))
    w = good.weights.copy()
    w[7, 0] += 1 << good.bits  # the last slot's weight becomes negative
    w[7, -1] -= 1 << good.bits
    with pytest.raises(apca.ApcaFormatError, match=rf"at byte {skin_at}: SKIN: vertex 7"):
        apca.decode(_skinned_file(dataclass_replace(good, weights=w), v=40, f=9))
    # A truncated JOINTS payload (CRC made valid), a chunk missing, a stray one, HEAD fields.
    truncated = _repacked(
        data,
        lambda cs: [
            Chunk(c.type, c.payload[:-4]) if c.type == _container.JOINTS else c for c in cs
        ],
    )
    with pytest.raises(apca.ApcaFormatError, match="JOINTS"):
        apca.decode(truncated)
    missing = _repacked(data, lambda cs: [c for c in cs if c.type != _container.SKIN])
    with pytest.raises(apca.ApcaFormatError, match="required chunk SKIN is missing"):
        apca.decode(missing)

    def head(edit):
        def go(cs):
            h = msgpack.unpackb(cs[0].payload)
            edit(h)
            return [Chunk(_container.HEAD, msgpack.packb(h))] + cs[1:]

        return _repacked(data, go)

    with pytest.raises(apca.ApcaFormatError, match="SKIN chunk present but HEAD has no skin"):
        apca.decode(head(lambda h: h.pop("skin")))
    with pytest.raises(apca.ApcaFormatError, match=r"skin\.K"):
        apca.decode(head(lambda h: h["skin"].update(K=0)))
    with pytest.raises(apca.ApcaFormatError, match=r"skin\.rot"):
        apca.decode(head(lambda h: h["skin"].update(rot=1)))
    # HEAD promising more track codes than the JOINTS payload may hold (§9.1), refused before
    # anything is allocated for them.
    with pytest.raises(apca.ApcaFormatError, match="JOINTS: HEAD .* promises"):
        apca.decode(head(lambda h: h.update(F=1 << 24)))
    with pytest.raises(apca.ApcaFormatError, match="needs format 1.4"):
        apca.decode(pack(unpack(data)[1], minor=3))


def dataclass_replace(coded, **changes):
    import dataclasses

    return dataclasses.replace(coded, **changes)


def test_cli_skin_options(tmp_path, character, capsys):
    c = character
    src = tmp_path / "walk.npz"
    apca.write_animation(src, c.frames, faces=c.faces, fps=30.0)
    out = tmp_path / "walk.apca"
    assert main(["encode", str(src), "-o", str(out), "--kg", "0.5", "--no-skin"]) == 0
    assert apca.info(out.read_bytes())["skin"] is None
    assert main(["encode", str(src), "-o", str(out), "--skin", "4", "--stream"]) == 2
    assert "--skin needs the in-memory encoder" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["encode", str(src), "-o", str(out), "--skin", "-2"])
    assert main(["info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["skin"] is None
    assert main(["info", str(VECTORS / "skin_corrective.apca")]) == 0
    assert "skin 4 bones × 3 influences" in capsys.readouterr().out
