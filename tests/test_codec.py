"""Encoder and decoders: round-trip error bounds, determinism, options, random access."""

import dataclasses

import numpy as np
import pytest

import apca
import jaxsimp


@pytest.fixture(scope="module")
def clip():
    return jaxsimp.procedural_animation(n_frames=40, rings=12, segments=8, shear=0.15)


def _errors(frames, data):
    return jaxsimp.animation_errors(frames, apca.decode_frames(apca.decode(data)))


def test_encode_is_deterministic(clip):
    frames, faces = clip
    assert apca.encode(frames, faces=faces, kg=0.3) == apca.encode(
        frames.copy(), faces=faces.copy(), kg=0.3
    )


@pytest.mark.parametrize("target", [1.0, 0.5, 0.1])
def test_kg_target_is_met(clip, target):
    frames, _ = clip
    assert _errors(frames, apca.encode(frames, kg=target))["kg"] <= target


def test_full_bases_reconstruct_to_quantisation_precision(clip):
    frames, faces = clip
    n = min(frames.shape[:2])
    data = apca.encode(frames, faces=faces, bases=(n, n, n), bits=20)
    err = _errors(frames, data)
    # Only quantisation is left, dominated by the mean shape's: at most √3·Δ_mean/2 per vertex.
    bound = 100 * np.sqrt(3) * 2.0**-16  # percent of the diagonal (Δ_mean ≤ 2·diag·2^-16)
    assert err["max"] < bound and err["kg"] < 0.01
    assert err["max"] < 0.1 * _errors(frames, apca.encode(frames, bases=(n, n, n), bits=12))["max"]


def test_more_bases_never_worse(clip):
    frames, _ = clip
    kgs = [_errors(frames, apca.encode(frames, bases=(k, k, k)))["kg"] for k in (0, 1, 2, 4, 8)]
    assert all(a >= b for a, b in zip(kgs, kgs[1:])) and kgs[-1] < 0.2 * kgs[0]


def test_affine_track_helps_under_rigid_motion(clip):
    frames, _ = clip
    with_affine = _errors(frames, apca.encode(frames, bases=(2, 2, 2)))["kg"]
    without = _errors(frames, apca.encode(frames, bases=(2, 2, 2), affine=False))["kg"]
    assert with_affine < without


def test_record_contents_and_metadata(clip):
    frames, faces = clip
    data = apca.encode(
        frames, faces=faces, fps=30.0, bases=(3, 0, 2), metadata={"shot": "A12", "take": [1, 2]}
    )
    rec = apca.decode(data)
    assert rec.n_bases == (3, 0, 2) and rec.n_frames == 40 and rec.n_vertices == 96
    assert rec.fps == 30.0 and rec.metadata == {"shot": "A12", "take": [1, 2]}
    np.testing.assert_array_equal(rec.faces, faces)
    np.testing.assert_allclose(rec.affine[:, 3], np.broadcast_to([0, 0, 0, 1], (40, 4)))
    info = apca.info(data)
    assert info["bases"] == {"x": 3, "y": 0, "z": 2} and info["bytes"] == len(data)
    assert info["bpvf"] == pytest.approx(8 * len(data) / (40 * 96))


def test_random_access_equals_full_decode(clip):
    frames, _ = clip
    rec = apca.decode(apca.encode(frames, bases=(2, 2, 2)))
    full = apca.decode_frames(rec)
    np.testing.assert_array_equal(apca.decode_frames(rec, 7, 19), full[7:19])
    assert apca.decode_frames(rec, 5, 5).shape == (0, 96, 3)
    with pytest.raises(ValueError, match=r"\[3, 50\)"):
        apca.decode_frames(rec, 3, 50)


def test_any_frame_range_decodes_to_the_same_bits():
    """Chunked decodes (CLI eval, --stream errors, USD export) equal the whole decode bit for bit,
    across the decoder's 64-frame blocks, with and without a track."""
    frames, _ = jaxsimp.procedural_animation(n_frames=150, rings=10, segments=8, shear=0.2)
    for affine in (True, False):
        rec = apca.decode(apca.encode(frames, kg=0.2, affine=affine))
        full = apca.decode_frames(rec)
        for start, stop in ((0, 1), (5, 9), (60, 70), (63, 129), (127, 150), (149, 150)):
            np.testing.assert_array_equal(apca.decode_frames(rec, start, stop), full[start:stop])
        np.testing.assert_array_equal(
            np.concatenate([apca.decode_frames(rec, t, min(t + 6, 150)) for t in range(0, 150, 6)]),
            full,
        )


def test_decoder_matches_the_spec_formula(clip):
    """Independent evaluation of spec/apca.md §5 against the decoder."""
    frames, _ = clip
    rec = apca.decode(apca.encode(frames, bases=(2, 1, 3)))
    t = 11
    y = np.stack(
        [
            rec.mean[:, a]
            + sum(rec.coeffs[a][t, i] * rec.bases[a][i] for i in range(rec.n_bases[a]))
            for a in range(3)
        ],
        -1,
    )
    expect = y @ rec.affine[t, :3, :3].T + rec.affine[t, :3, 3]
    np.testing.assert_allclose(apca.decode_frames(rec, t, t + 1)[0], expect, rtol=0, atol=1e-5)


def test_decode_frames_applies_any_affine_and_identity_exactly(clip):
    frames, _ = clip
    rec = apca.decode(apca.encode(frames, bases=(2, 1, 3), affine=False))
    y = np.stack([rec.mean[:, a] + rec.coeffs[a] @ rec.bases[a] for a in range(3)], -1)
    np.testing.assert_allclose(apca.decode_frames(rec), y, rtol=0, atol=1e-6 * np.abs(y).max())
    rng = np.random.default_rng(5)
    affine = np.tile(np.eye(4), (rec.n_frames, 1, 1))
    affine[:, :3, :] += rng.standard_normal((rec.n_frames, 3, 4))
    tracked = dataclasses.replace(rec, affine=affine)
    expect = np.einsum("fij,fvj->fvi", affine[:, :3, :3], y) + affine[:, None, :3, 3]
    got = apca.decode_frames(tracked, 4, 9)
    assert got.dtype == np.float32 and got.flags.c_contiguous and got.flags.writeable
    np.testing.assert_allclose(got, expect[4:9], rtol=0, atol=1e-5 * np.abs(expect).max())


def test_single_frame_single_vertex_and_static_clips():
    one = np.array([[[1.0, 2.0, 3.0]]], np.float32)
    np.testing.assert_allclose(apca.decode_frames(apca.decode(apca.encode(one))), one, atol=1e-4)
    static = np.repeat(jaxsimp.procedural_animation(n_frames=1)[0], 5, axis=0)
    data = apca.encode(static)
    assert apca.decode(data).n_bases == (0, 0, 0)
    assert 0.85 * 0.5 <= _errors(static, data)["kg"] <= 0.5
    fixed = apca.encode(static, bases=(0, 0, 0))
    assert _errors(static, fixed)["max"] < 1e-2


def test_flat_mesh_falls_back_to_translation_track():
    grid = np.stack(np.meshgrid(np.arange(5.0), np.arange(4.0)), -1).reshape(-1, 2)
    flat = np.concatenate([grid, np.zeros((20, 1))], 1)[None] + np.arange(6.0)[:, None, None] * [
        0.3,
        0.1,
        0.2,
    ]
    data = apca.encode(flat.astype(np.float32), bases=(1, 1, 1))
    assert apca.decode(data).params["affine"] == "translation"
    assert _errors(flat, data)["kg"] <= 0.5
    # The rate-distortion encoder skips an affine track it cannot invert.
    assert _errors(flat, apca.encode(flat.astype(np.float32)))["kg"] <= 0.5


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(frames=np.zeros((2, 3))), r"shape \[F, V, 3\], got \(2, 3\)"),
        (dict(frames=np.zeros((0, 3, 3))), "at least one frame"),
        (dict(frames=np.full((2, 3, 3), np.nan)), "NaN or Inf \\(first at frame 0\\)"),
        (dict(faces=np.array([[0, 1, 99]])), r"\[0, 95\], got range \[0, 99\]"),
        (dict(fps=0.0), "fps must be a positive"),
        (dict(bases=(1, 2, 500)), r"\[0, 40\], got \(1, 2, 500\)"),
        (dict(kg=-1.0), "kg must be a positive"),
        (dict(kg=0.5, bases=(1, 1, 1)), "at most one of bases, kg"),
        (dict(bits=30), r"bits must be in \[4, 20\], got 30"),
    ],
)
def test_bad_arguments_name_the_value(clip, kwargs, message):
    frames = kwargs.pop("frames", clip[0])
    with pytest.raises(ValueError, match=message):
        apca.encode(frames, **kwargs)


def test_metadata_must_be_msgpack(clip):
    with pytest.raises(TypeError, match="metadata"):
        apca.encode(clip[0], bases=(0, 0, 0), metadata={"f": object()})


def test_atomic_write_and_read_errors(tmp_path, clip, monkeypatch):
    data = apca.encode(clip[0], bases=(1, 1, 1))
    path = tmp_path / "a.apca"
    apca.write(path, data)
    assert apca.read(path).n_bases == (1, 1, 1)

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("os.replace", broken)
    with pytest.raises(apca.ApcaError, match="b.apca: cannot write: No space left"):
        apca.write(tmp_path / "b.apca", data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.apca"]
    monkeypatch.undo()
    with pytest.raises(apca.ApcaError, match="missing.apca: cannot read"):
        apca.read(tmp_path / "missing.apca")
    (tmp_path / "bad.apca").write_bytes(b"nope")
    with pytest.raises(apca.ApcaFormatError, match="bad.apca: .*expected at least"):
        apca.read(tmp_path / "bad.apca")


def test_small_but_real_components_are_kept():
    """A mode of 1e-3 of the largest on 20,000 vertices: under the usual rank tolerance
    eps·max(F, V) = 2.4e-3, far above float32 noise, and it carries real error."""
    rng = np.random.default_rng(3)
    t = np.linspace(0, 1, 30)
    modes = rng.standard_normal((4, 20000, 3))
    scales = np.array([1.0, 1e-1, 1e-2, 1e-3])
    frames = np.einsum(
        "k,fk,kvi->fvi", scales, np.stack([np.sin((k + 1) * 3 * t) for k in range(4)], 1), modes
    )
    frames += rng.standard_normal((20000, 3))[None]
    kg = [
        _errors(
            frames, apca.encode(frames.astype(np.float32), bases=(k, k, k), bits=20, affine=False)
        )["kg"]
        for k in (3, 4)
    ]
    assert kg[1] < 0.2 * kg[0]
