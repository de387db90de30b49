"""Memory bounds of the .apca decoder (spec/apca.md §9.1): no decompression bombs.

Files are crafted with the project's own container (`_container.pack`, `Chunk`, `head_map`) and
lossless stage (`_rans.encode_blocks`); only the all-zero blocks of the bombs are written out by
hand (one byte per block, checked against `encode_blocks`), so that crafting them allocates
nothing. The property: decoding n file bytes allocates O(n) plus the frames asked for, and a
HEAD that promises a stream more decoded bytes than 65,536 per payload byte + 1 MiB is refused
before anything is allocated.
"""

import os
import pathlib
import resource
import subprocess
import sys
import time
import tracemalloc

import msgpack
import numpy as np
import pytest
import zstandard

import apca
from apca import _container
from apca._cli import main
from apca._container import Chunk, Envelope, head_map, pack
from apca._payloads import face_chain, pack_streams
from apca._rans import _varint, encode_blocks
from apca._zstd_planes import encode_ints

STEPS = {"mean": 1.0, "bases": [1.0, 1.0, 1.0], "coeffs": [1.0, 1.0, 1.0], "lin": 0.0, "trans": 0.0}
AFFINE_STEPS = dict(STEPS, lin=2.0**-20, trans=2.0**-10)


def _file(*, F, V, ks, streams, affine=False, steps=STEPS) -> bytes:
    """A codec-2 file (predict 0, no faces) from stream payloads by name, not size-checked."""
    head = head_map(
        Envelope(fps=24.0),
        n_frames=F,
        n_vertices=V,
        ks=ks,
        affine=affine,
        entropy=_container.ENTROPY_ANS_BLOCKS,
        steps=steps,
        params={},
        predict=_container.PREDICT_INDEX,
        predict_w=0,
    )
    chunks = [Chunk(_container.HEAD, msgpack.packb(head, use_bin_type=True))]
    chunks += [Chunk(_container.CHUNK_IDS[name], payload) for name, payload in streams.items()]
    return pack(chunks, minor=_container.MINOR_OF_CODEC[_container.ENTROPY_ANS_BLOCKS])


def _zero_blocks(sizes) -> bytes:
    """`encode_blocks` of all-zero blocks of these sizes, without the arrays: a block of n ≤ 4
    values is n zero varints, a larger one the single byte L = 0; no ANS words."""
    header = b"".join(bytes(n) if n <= 4 else b"\0" for n in sizes)
    return _varint(len(header)) + header


def _zero_streams(F, V, ks):
    """All-zero MEAN, BASES (activity 0 puts a row's V residuals in class 0), COEFFS."""
    bases = [n for k in ks for n in [k, k] + [V, 0, 0, 0, 0] * k]
    return {
        "MEAN": _zero_blocks([1, V - 1] * 3),
        "BASES": _zero_blocks(bases),
        "COEFFS": _zero_blocks([F] * sum(ks)),
    }


def test_zero_blocks_are_the_encoders_bytes():
    F, V, ks = 7, 9, (2, 0, 1)
    bases = [np.zeros(n, np.int64) for k in ks for n in [k, k] + [V, 0, 0, 0, 0] * k]
    assert _zero_blocks([len(b) for b in bases]) == encode_blocks(bases)
    data = _file(F=F, V=V, ks=ks, streams=_zero_streams(F, V, ks))
    frames = apca.decode_frames(apca.decode(data))
    assert frames.shape == (F, V, 3) and not frames.any()


# The reported bomb: 24,858 bytes, all-zero blocks, F = 4096, V = 60000, k = 4096 per axis; its
# 12,296-byte BASES payload promises 737,304,576 codes (2.9 GB), the old decoder went to 10.6 GB.
BOMB = dict(F=4096, V=60000, ks=(4096, 4096, 4096))
# Scaled down so that the decoder before the bound decoded it (≈ 8 M codes, ~200 MB) quickly.
SMALL_BOMB = dict(F=32, V=80000, ks=(32, 32, 32))


def _bomb(F, V, ks) -> bytes:
    return _file(F=F, V=V, ks=ks, streams=_zero_streams(F, V, ks))


def test_reported_bomb_is_the_reported_file():
    data = _bomb(**BOMB)
    assert len(data) == 24858
    assert len(_zero_streams(**BOMB)["BASES"]) == 12296


@pytest.mark.parametrize("shape", [SMALL_BOMB, BOMB], ids=["scaled", "reported"])
def test_bomb_refused_before_allocating(shape):
    data = _bomb(**shape)
    codes = sum(shape["ks"]) * shape["V"] + 2 * sum(shape["ks"])
    payload = len(_zero_streams(**shape)["BASES"])
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with pytest.raises(apca.ApcaFormatError) as err:
            apca.decode(data)
        seconds = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    message = str(err.value)
    assert "\n" not in message and message.count("BASES") == 1
    assert f"promises {4 * codes} decoded bytes" in message
    assert f"bound of {65536 * payload + (1 << 20)} bytes for its {payload}-byte payload" in message
    assert seconds < 0.5, seconds
    assert peak < 50e6 and peak < 100 * len(data) + 4e6, peak


def _limit_memory():
    # The child may use 3 GiB of address space: a decoder without the bound dies quickly there
    # instead of taking 10 GB of this machine.
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))


def test_cli_refuses_the_reported_bomb_in_one_line(tmp_path):
    src, out = tmp_path / "h.apca", tmp_path / "o.npz"
    src.write_bytes(_bomb(**BOMB))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), OPENBLAS_NUM_THREADS="1")
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "apca", "decode", str(src), "-o", str(out), "--frames", "0:1"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        preexec_fn=_limit_memory,
    )
    assert proc.returncode == 1, proc.stderr[-2000:]
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"apca decode: {src}: at byte "), lines
    assert "BASES: HEAD (F = 4096, V = 60000, T = 0, k = [4096, 4096, 4096]) promises" in lines[0]
    assert "2949218304 decoded bytes" in lines[0] and "bound of 806879232 bytes" in lines[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["h.apca"]
    assert time.perf_counter() - t0 < 30


def _bases_at(V):
    """k = (1, 0, 0): BASES holds V + 2 codes in 4 payload bytes, at the bound for V = 327678."""
    rng = np.random.default_rng(0)
    mean = [rng.integers(-3, 4, V) * (rng.random(V) < 0.01) for _ in range(3)]
    blocks = [b for m in mean for b in (m[:1], m[1:])]
    streams = {
        "MEAN": encode_blocks(blocks),
        "BASES": encode_blocks([np.zeros(n, np.int64) for n in (1, 1, V, 0, 0, 0, 0)]),
        "COEFFS": encode_blocks([np.array([5])]),
    }
    assert len(streams["BASES"]) == 4
    return _file(F=1, V=V, ks=(1, 0, 0), streams=streams), np.cumsum(np.stack(mean, 1), 0)


def _coeffs_at(F):
    """V = 8, k = (1, 0, 0): COEFFS holds F codes in 2 payload bytes, at the bound for F =
    294912; each frame is the mean shape (its only basis row is zero)."""
    V = 8
    streams = {
        "MEAN": encode_blocks([b for a in range(3) for b in (np.array([a + 1]), np.arange(V - 1))]),
        "BASES": encode_blocks([np.zeros(n, np.int64) for n in (1, 1, V, 0, 0, 0, 0)]),
        "COEFFS": encode_blocks([np.zeros(F, np.int64)]),
    }
    assert len(streams["COEFFS"]) == 2
    mean = np.cumsum(np.stack([np.r_[a + 1, np.arange(V - 1)] for a in range(3)], 1), 0)
    return _file(F=F, V=V, ks=(1, 0, 0), streams=streams), mean


@pytest.mark.parametrize(
    "name, make, at_bound",
    [("BASES", _bases_at, 327678), ("COEFFS", _coeffs_at, 294912)],
)
def test_stream_exactly_at_the_bound_decodes_one_code_over_is_refused(name, make, at_bound):
    payload = {"BASES": 4, "COEFFS": 2}[name]
    bound = 65536 * payload + (1 << 20)
    data, mean = make(at_bound)
    record = apca.decode(data)
    frame = apca.decode_frames(record, 0, 1)
    np.testing.assert_array_equal(frame[0], mean.astype(np.float32))
    over, _ = make(at_bound + 1)
    with pytest.raises(apca.ApcaFormatError) as err:
        apca.decode(over)
    message = str(err.value)
    assert f"{name}: HEAD (" in message and "\n" not in message
    assert f"promises {bound + 4} decoded bytes" in message
    assert f"bound of {bound} bytes for its {payload}-byte payload" in message


def test_encoder_refuses_to_write_a_file_over_the_bound():
    F, V, ks = 1, 327679, (1, 0, 0)
    head = dict(
        n_frames=F,
        n_vertices=V,
        ks=ks,
        affine=False,
        entropy=2,
        steps=STEPS,
        params={},
        predict=0,
        predict_w=0,
    )
    streams = dict(_zero_streams(F, V, ks), MEAN=b"\0" * 64)
    with pytest.raises(apca.ApcaFormatError, match=r"BASES: HEAD .* decoders refuse"):
        _container.file_bytes(Envelope(fps=24.0), streams=streams, **head)
    streams["BASES"] = b"\0" * 5
    assert _container.file_bytes(Envelope(fps=24.0), streams=streams, **head)


def _traced_peak(fn) -> int:
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def _decode_first_frame(src, out):
    assert main(["decode", str(src), "-o", str(out), "--frames", "0:1"]) == 0


def test_cli_decode_of_one_frame_of_a_static_long_file_allocates_no_track(tmp_path):
    # F = 2^21 identical frames (k = 0, no AFFINE) promise no codes beyond the mean shape; the
    # decoder before the bound materialised the identity track: 2^21 · 128 bytes = 256 MiB.
    F, V = 1 << 21, 1024
    src = tmp_path / "static.apca"
    src.write_bytes(_file(F=F, V=V, ks=(0, 0, 0), streams=_zero_streams(F, V, (0, 0, 0))))
    _decode_first_frame(src, tmp_path / "warm.npz")  # imports and compiles once
    peak = _traced_peak(lambda: _decode_first_frame(src, tmp_path / "o.npz"))
    assert peak < 4e6, peak
    assert apca.read_animation(tmp_path / "o.npz").frames.shape == (1, V, 3)


def test_cli_decode_of_one_frame_of_a_long_file_is_bounded_by_the_model(tmp_path):
    # 2^17 frames × 2048 vertices would be 3.2 GB of float32 frames; the model (coefficients
    # and track) is F·(k + 12) codes. One frame must cost the model and the bases, not F·V.
    F, V, ks = 1 << 17, 2048, (2, 2, 2)
    rng = np.random.default_rng(1)

    def walk(*shape):  # integer codes with small steps (a 30 % chance of ±1)
        return np.cumsum(rng.integers(-1, 2, shape) * (rng.random(shape) < 0.3), 0)

    streams = pack_streams(
        walk(V, 3),
        [rng.integers(-50, 51, (k, V)) for k in ks],
        [np.zeros(k, np.int64) for k in ks],
        [walk(F, k) for k in ks],
        walk(F, 12),
        None,
        0,
        [np.zeros(k, np.int64) for k in ks],
    )
    data = _file(F=F, V=V, ks=ks, streams=streams, affine=True, steps=AFFINE_STEPS)
    src = tmp_path / "long.apca"
    src.write_bytes(data)
    codes = F * (sum(ks) + 12) + V * (3 + sum(ks)) + 2 * sum(ks)
    _decode_first_frame(src, tmp_path / "warm.npz")
    peak = _traced_peak(lambda: _decode_first_frame(src, tmp_path / "o.npz"))
    assert peak < 16 * 4 * codes + 4e6, (peak, 4 * codes)
    assert peak < F * V * 12 / 20
    record = apca.decode(data)
    frame = apca.read_animation(tmp_path / "o.npz").frames[0]
    y = record.mean + np.stack([record.coeffs[a][0] @ record.bases[a] for a in range(3)], 1)
    expect = y @ record.affine[0, :3, :3].T + record.affine[0, :3, 3]
    np.testing.assert_allclose(frame, expect, rtol=0, atol=1e-5 * np.abs(expect).max())


def test_zstd_frame_declaring_more_than_head_is_refused_before_allocating():
    # spec/vectors/tiny.apca (codec 1, V = 4) with a MEAN whose zstd frame declares (and holds)
    # 256 MiB of zeros: python-zstandard allocates a declared size whatever max_output_size says.
    tiny = (pathlib.Path(__file__).parents[1] / "spec" / "vectors" / "tiny.apca").read_bytes()
    minor, chunks = _container.unpack(tiny)
    big = zstandard.ZstdCompressor(write_content_size=True).compress(bytes(1 << 28))
    forged = pack(
        [Chunk(c.type, big, c.required) if c.type == _container.MEAN else c for c in chunks],
        minor=minor,
    )
    message = "MEAN: zstd frame declares 268435456 decoded bytes, expected 48"
    peak = _traced_peak(lambda: pytest.raises(apca.ApcaFormatError, apca.decode, forged))
    with pytest.raises(apca.ApcaFormatError, match=message):
        apca.decode(forged)
    assert peak < 20e6, peak


def _fan(m: int) -> bytes:
    """Codec 3 (mesh levels), k = 0: seed 0, a ring 1..m at level 1 and an apex m + 1 whose m
    parents are the whole ring. A table of parents padded to the most parents is (m + 2) · m."""
    i = np.arange(1, m)
    faces = np.concatenate(
        [np.stack([0 * i, i, i + 1], 1), np.stack([np.full_like(i, m + 1), i + 1, i], 1)]
    )
    V = m + 2
    head = head_map(
        Envelope(fps=24.0, n_faces=len(faces)),
        n_frames=1,
        n_vertices=V,
        ks=(0, 0, 0),
        affine=False,
        entropy=_container.ENTROPY_ANS_CONTEXT,
        steps=STEPS,
        params={},
        predict=_container.PREDICT_MESH,
        predict_w=0,
    )
    chunks = [
        Chunk(_container.HEAD, msgpack.packb(head, use_bin_type=True)),
        Chunk(_container.MEAN, _zero_blocks([1, V - 1] * 3)),
        Chunk(_container.BASES, _zero_blocks([])),
        Chunk(_container.COEFFS, _zero_blocks([])),
        Chunk(_container.FACES, encode_ints(face_chain(faces))),
    ]
    return pack(chunks, minor=_container.MINOR_OF_CODEC[_container.ENTROPY_ANS_CONTEXT])


def test_codec3_parents_of_a_fan_cost_memory_linear_in_the_faces():
    # 1.2 kB of file; the padded parent table of the decoder before was 8000² · 8 bytes = 0.5 GB.
    data = _fan(8000)
    assert len(data) < 1500
    # Once untraced first: loading (or compiling) the numba kernels allocates tens of MB of
    # Python objects the first time a process decodes, whatever the file.
    apca.decode(_fan(8))
    peak = _traced_peak(lambda: apca.decode(data))
    assert peak < 20e6, peak
    assert not apca.decode_frames(apca.decode(data), 0, 1).any()
