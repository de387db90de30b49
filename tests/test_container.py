"""Framing, hostile input and spec-vs-code consistency of the .apca container."""

import dataclasses
import pathlib
import re
import struct
import zlib

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import apca
import jaxsimp
from apca import _container
from apca._container import Chunk, pack, unpack
from apca._zstd_planes import encode_ints

SPEC = (pathlib.Path(__file__).parents[1] / "spec" / "apca.md").read_text()
TINY = (pathlib.Path(__file__).parents[1] / "spec" / "vectors" / "tiny.apca").read_bytes()


def test_pack_unpack_round_trip_and_layout():
    chunks = [Chunk(1, b"head"), Chunk(9, b"", required=False), Chunk(3, bytes(range(256)))]
    data = pack(chunks)
    magic, major, minor, flags, total, table_len, crc = _container.PREAMBLE.unpack_from(data)
    assert (magic, major, minor, flags, total) == (b"APCA", 1, _container.MINOR, 0, len(data))
    assert crc == zlib.crc32(data[: 20 + table_len][20:], zlib.crc32(data[:16]))
    assert msgpack.unpackb(data[20 : 20 + table_len]) == [
        [1, 1, 4, zlib.crc32(b"head")],
        [9, 0, 0, 0],
        [3, 1, 256, zlib.crc32(bytes(range(256)))],
    ]
    assert unpack(data) == (_container.MINOR, chunks)
    assert unpack(pack(chunks, minor=0)) == (0, chunks)


def test_spec_tables_match_layout_constants():
    assert _container.PREAMBLE_SIZE == 20 and "| 16 | 4 | table_crc |" in SPEC
    assert (
        f"| 4 | 1 | major | {_container.MAJOR} |" in SPEC
        and f"| 5 | 1 | minor | {_container.MINOR} |" in SPEC
    )
    assert "`41 50 43 41`" in SPEC and _container.MAGIC.hex(" ") == "41 50 43 41"
    rows = dict((int(i), n) for i, n in re.findall(r"^\| (\d+) \| ([A-Z]+) \|", SPEC, re.M))
    assert rows == _container.CHUNK_NAMES
    required = dict(re.findall(r"^\| \d+ \| ([A-Z]+) \| ([^|]+?) \|", SPEC, re.M))
    assert required == {
        "HEAD": "set",
        "MEAN": "set",
        "BASES": "set",
        "COEFFS": "set",
        "AFFINE": "set",
        "FACES": _FACES_FLAG,
        "META": "clear",
        "SKIN": "set",
        "JOINTS": "set",
    }
    assert f"### 6.1 Entropy codec {_container.ENTROPY_ZSTD_PLANES}:" in SPEC


_FACES_FLAG = "set iff HEAD.predict = 1 (1.1+); else clear (so always in 1.0)"


def _spec_faces_required(head: dict) -> bool:
    """FACES's required flag as spec §3's table gives it for a file with this HEAD."""
    cell = re.search(r"^\| 6 \| FACES \| ([^|]+?) \|", SPEC, re.M).group(1)
    if cell in ("set", "clear"):
        return cell == "set"
    assert cell == _FACES_FLAG, f"spec §3 FACES flag {cell!r} has no rule here"
    return head.get("predict") == 1


@pytest.mark.parametrize("options", [{"bases": (1, 1, 1)}, {"kg": 1.0}], ids=["1.0", "1.2"])
def test_faces_required_flag_is_what_the_spec_says(options):
    frames, faces = jaxsimp.procedural_animation(n_frames=8, rings=5, segments=4)
    minor, chunks = unpack(apca.encode(frames, faces=faces, **options))
    head = msgpack.unpackb(chunks[0].payload)
    (flag,) = [c.required for c in chunks if c.type == _container.FACES]
    # The 1.0 encoder (explicit bases) never predicts over the mesh; the 1.1/1.2 one always
    # does when there are faces.
    assert (minor > 0, head.get("predict"), flag) == (
        (False, None, False) if "bases" in options else (True, 1, True)
    )
    assert flag == _spec_faces_required(head)


def _spec_preamble_matches() -> bool:
    block = SPEC[SPEC.index("## 11.") : SPEC.index("### 11.1")]
    spec_hex = " ".join(re.findall(r"^    ((?:[0-9a-f]{2} )+)", block, re.M)).split()
    return spec_hex == TINY[:20].hex(" ").split()


def test_worked_example_preamble_bytes():
    assert _spec_preamble_matches()


def test_every_truncation_is_rejected():
    for n in range(len(TINY)):
        with pytest.raises(apca.ApcaFormatError):
            apca.decode(TINY[:n])


def test_every_single_bit_flip_is_rejected():
    data = bytearray(TINY)
    for i in range(len(data)):
        for bit in range(8):
            data[i] ^= 1 << bit
            # A flipped major-version byte is a version error; everything else a format error.
            with pytest.raises(apca.ApcaVersionError if i == 4 else apca.ApcaFormatError):
                apca.decode(bytes(data))
            data[i] ^= 1 << bit


def test_trailing_bytes_are_rejected_with_offset():
    with pytest.raises(
        apca.ApcaFormatError, match="total length field says 529 bytes, file has 530"
    ):
        apca.decode(TINY + b"\0")


def test_unknown_major_version_is_a_version_error():
    data = bytearray(TINY)
    data[4] = 2
    with pytest.raises(apca.ApcaVersionError, match="major version 2"):
        apca.decode(bytes(data))


def _reframe(head_update=None, extra=None, drop=None, payload_for=None):
    """Rebuild TINY with a modified HEAD or chunk list, valid CRCs (only content is hostile)."""
    _, chunks = unpack(TINY)
    out = []
    for c in chunks:
        if drop is not None and c.type == drop:
            continue
        if c.type == _container.HEAD and head_update:
            head = msgpack.unpackb(c.payload)
            head.update(head_update)
            c = Chunk(_container.HEAD, msgpack.packb(head))
        if payload_for and c.type in payload_for:
            c = Chunk(c.type, payload_for[c.type], c.required)
        out.append(c)
    return pack(out + (extra or []))


@pytest.mark.parametrize(
    "update, message",
    [
        ({"F": 2**40}, "HEAD field 'F'"),
        ({"V": 0}, "HEAD field 'V'"),
        ({"V": 1 << 26}, "MEAN: HEAD (F = 3, V = 67108864, T = 4, k = [1, 1, 1]) promises"),
        ({"k": [1, 1]}, "HEAD field 'k'"),
        ({"k": [99, 1, 1]}, "HEAD field 'k'"),
        ({"fps": -1.0}, "HEAD field 'fps'"),
        ({"affine": 1}, "HEAD field 'affine'"),
        ({"entropy": 7}, "HEAD field 'entropy'"),
        ({"steps": {"mean": 1.0}}, "HEAD steps.bases"),
        ({"T": 5}, "FACES: zstd frame declares 48 decoded bytes, expected 60"),
        ({"F": 4}, "expected"),
    ],
)
def test_hostile_head_fields(update, message):
    with pytest.raises(apca.ApcaFormatError, match=re.escape(message)):
        apca.decode(_reframe(head_update=update))


def test_unknown_required_chunk_refused_and_optional_skipped():
    with pytest.raises(apca.ApcaFormatError, match="unknown chunk type 77 is marked required"):
        apca.decode(_reframe(extra=[Chunk(77, b"x", required=True)]))
    rec = apca.decode(_reframe(extra=[Chunk(77, b"x", required=False)]))
    np.testing.assert_array_equal(apca.decode_frames(rec), apca.decode_frames(apca.decode(TINY)))


def test_missing_duplicate_and_corrupt_chunks():
    with pytest.raises(apca.ApcaFormatError, match="required chunk BASES is missing"):
        apca.decode(_reframe(drop=_container.BASES))
    with pytest.raises(apca.ApcaFormatError, match="COEFFS appears twice"):
        apca.decode(_reframe(extra=[Chunk(_container.COEFFS, b"")]))
    # A zstd frame header that declares MEAN's 48 bytes, then garbage.
    corrupt = encode_ints(np.zeros(12))[:6] + b" garbage"
    with pytest.raises(apca.ApcaFormatError, match="MEAN: entropy-coded stream is corrupt"):
        apca.decode(_reframe(payload_for={_container.MEAN: corrupt}))
    with pytest.raises(apca.ApcaFormatError, match="MEAN: zstd frame declares 103 decoded b"):
        apca.decode(_reframe(payload_for={_container.MEAN: b"\x28\xb5\x2f\xfd garbage"}))
    with pytest.raises(apca.ApcaFormatError, match="face indices must lie in"):
        apca.decode(_reframe(payload_for={_container.FACES: encode_ints(np.full((4, 3), 9))}))


def test_chunk_errors_name_the_chunk():
    # TINY's chunks: HEAD, MEAN, BASES (chunk 2, bytes 348..382), COEFFS, AFFINE, FACES.
    data = bytearray(TINY)
    data[350] ^= 0x01
    with pytest.raises(apca.ApcaFormatError) as err:
        apca.decode(bytes(data))
    assert str(err.value).startswith("at byte 348: BASES (chunk 2) CRC-32 mismatch: stored ")
    forged = pack([Chunk(_container.HEAD, b"h"), Chunk(42, b"x", required=False)])[:-1]
    table_len = struct.unpack_from("<I", forged, 12)[0]
    forged = bytearray(forged)
    struct.pack_into("<I", forged, 8, len(forged))
    struct.pack_into(
        "<I", forged, 16, zlib.crc32(forged[20 : 20 + table_len], zlib.crc32(forged[:16]))
    )
    with pytest.raises(apca.ApcaFormatError, match=r"type 42 \(chunk 1\) needs 1 bytes, 0 remain"):
        apca.decode(bytes(forged))


def test_oversized_length_and_count_fields():
    data = bytearray(TINY)
    struct.pack_into("<I", data, 12, 2**32 - 1)
    with pytest.raises(apca.ApcaFormatError, match="chunk table length"):
        apca.decode(bytes(data))
    table = msgpack.packb([[1, 1, 2**32 - 1, 0]])
    head = _container.PREAMBLE.pack(b"APCA", 1, 0, 0, 20 + len(table), len(table), 0)[:16]
    forged = head + zlib.crc32(table, zlib.crc32(head)).to_bytes(4, "little") + table
    with pytest.raises(apca.ApcaFormatError, match=r"HEAD \(chunk 0\) needs 4294967295 bytes, 0 r"):
        apca.decode(forged)
    many = msgpack.packb([[1, 0, 0, 0]] * 1000)
    head = _container.PREAMBLE.pack(b"APCA", 1, 0, 0, 20 + len(many), len(many), 0)[:16]
    forged = head + zlib.crc32(many, zlib.crc32(head)).to_bytes(4, "little") + many
    with pytest.raises(apca.ApcaFormatError, match="not valid msgpack"):
        apca.decode(forged)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_random_bytes_are_rejected(blob):
    with pytest.raises(apca.ApcaError):
        apca.decode(blob)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, len(TINY) - 1), st.binary(min_size=1, max_size=8))
def test_random_overwrites_are_rejected_or_decode_exactly(pos, junk):
    data = bytearray(TINY)
    data[pos : pos + len(junk)] = junk
    data = bytes(data[: len(TINY)])
    if data == TINY:
        return
    with pytest.raises(apca.ApcaError):
        apca.decode(data)


@pytest.mark.parametrize("encoder", [[1, 2], "x", 3.5])
def test_head_encoder_that_is_not_a_map_is_a_format_error(encoder):
    data = (pathlib.Path(__file__).parents[1] / "spec" / "vectors" / "tiny.apca").read_bytes()
    minor, chunks = _container.unpack(data)
    head = msgpack.unpackb(chunks[0].payload)
    head["encoder"] = encoder
    chunks[0] = _container.Chunk(chunks[0].type, msgpack.packb(head), required=True)
    with pytest.raises(apca.ApcaFormatError, match="HEAD field 'encoder'"):
        apca.decode(_container.pack(chunks, minor=minor))


def test_steps_whose_products_overflow_float32_are_a_format_error():
    data = (pathlib.Path(__file__).parents[1] / "spec" / "vectors" / "tiny.apca").read_bytes()
    minor, chunks = _container.unpack(data)
    head = msgpack.unpackb(chunks[0].payload)
    head["steps"]["mean"] = 1e37  # each step is finite, the mean's codes times it are not
    chunks[0] = _container.Chunk(chunks[0].type, msgpack.packb(head), required=True)
    record = apca.decode(_container.pack(chunks, minor=minor))
    with pytest.raises(apca.ApcaFormatError, match="beyond float32"):
        apca.decode_frames(record)


@pytest.mark.parametrize("name", ["tiny", "affine_3"])
def test_overflow_is_caught_in_the_affine_and_the_plain_interleave(name):
    """decode_frames checks finiteness inside its interleave pass (both kernels: with and
    without a per-frame affine), including when only one frame of a range overflows."""
    data = (pathlib.Path(__file__).parents[1] / "spec" / "vectors" / f"{name}.apca").read_bytes()
    record = apca.decode(data)
    assert np.isfinite(apca.decode_frames(record)).all()
    coeffs = [c.copy() for c in record.coeffs]
    coeffs[0][-1, 0] = 1e300  # finite binary64, beyond float32 in the last frame only
    bad = dataclasses.replace(record, coeffs=tuple(coeffs))
    n = record.n_frames
    np.testing.assert_array_equal(
        apca.decode_frames(bad, 0, n - 1), apca.decode_frames(record, 0, n - 1)
    )
    with pytest.raises(apca.ApcaFormatError, match="beyond float32"):
        apca.decode_frames(bad, n - 1, n)


def test_interleave_flags_inf_and_nan_but_not_large_finite_values():
    from apca._decode_kernel import interleave

    big = np.finfo(np.float32).max
    planes = np.full((3, 2, 4), big, np.float32)  # finite, though x0 + x1 overflows
    out = np.empty((2, 4, 3), np.float32)
    assert interleave(planes, 0, None, out)
    assert interleave(planes, 0, np.broadcast_to(np.eye(4), (2, 4, 4)), out)
    for bad in (np.inf, -np.inf, np.nan):
        planes[2, 1, 3] = bad
        assert not interleave(planes, 0, None, out)
        assert not interleave(planes, 0, np.broadcast_to(np.eye(4), (2, 4, 4)), out)
        assert interleave(planes[:, :1], 0, None, out[:1])  # the bad value's frame not asked


# ---- the error rules of spec §9.3, one file per rule ------------------------------------------

ALL = (pathlib.Path(__file__).parents[1] / "spec" / "vectors" / "all_chunks.apca").read_bytes()


def _with_payload(data: bytes, ctype: int, change) -> tuple[bytes, int]:
    """`data` with chunk `ctype`'s payload replaced by change(payload), CRCs valid; and the
    file offset of that payload."""
    minor, chunks = unpack(data)
    out = [
        Chunk(c.type, change(c.payload) if c.type == ctype else c.payload, c.required)
        for c in chunks
    ]
    data = pack(out, minor=minor)
    return data, next(c.offset for c in unpack(data)[1] if c.type == ctype)


def test_crc_mismatch_in_a_skipped_chunk_is_refused():
    _, chunks = unpack(ALL)
    at = next(c.offset for c in chunks if c.type == 200)
    data = bytearray(ALL)
    data[at + 3] ^= 0x20  # the unknown optional chunk, which a decoder otherwise skips
    with pytest.raises(apca.ApcaFormatError, match=r"type 200 \(chunk 2\) CRC-32 mismatch") as err:
        apca.decode(bytes(data))
    assert err.value.offset == at


@pytest.mark.parametrize(
    "extra",
    [b"\0", encode_ints(np.zeros(12)), b"\x50\x2a\x4d\x18\0\0\0\0"],
    ids=["one byte", "a second frame", "a skippable frame"],
)
@pytest.mark.parametrize("data, ctype", [(TINY, _container.MEAN), (ALL, _container.FACES)])
def test_bytes_after_a_zstd_frame_are_refused_at_their_offset(data, ctype, extra):
    bad, at = _with_payload(data, ctype, lambda p: p + extra)
    length = len(unpack(data)[1][[c.type for c in unpack(data)[1]].index(ctype)].payload)
    with pytest.raises(apca.ApcaFormatError, match="bytes after the zstd frame") as err:
        apca.decode(bad)
    assert err.value.offset == at + length


@pytest.mark.parametrize("ctype", [_container.HEAD, _container.META])
def test_bytes_after_a_msgpack_chunk_are_refused(ctype):
    bad, at = _with_payload(ALL, ctype, lambda p: p + b"\xc0")
    with pytest.raises(apca.ApcaFormatError, match="not valid msgpack: .*extra data") as err:
        apca.decode(bad)
    assert err.value.offset == at


@pytest.mark.parametrize(
    "change",
    [
        lambda p: bytes([p[0] + 1]) + p[1 : 1 + p[0]] + b"\0" + p[1 + p[0] :],  # a header byte
        lambda p: p + (1).to_bytes(4, "little"),  # a word
        lambda p: p + b"\1",  # not a whole word
    ],
    ids=["header byte", "ANS word", "partial word"],
)
def test_leftover_bytes_in_an_ans_payload_are_refused(change):
    _, chunks = unpack(ALL)
    mean = next(c for c in chunks if c.type == _container.MEAN)
    assert mean.payload[0] < 0x80  # a one-byte varint H
    bad, at = _with_payload(ALL, _container.MEAN, change)
    with pytest.raises(apca.ApcaFormatError, match="MEAN: ") as err:
        apca.decode(bad)
    assert at <= err.value.offset <= at + len(mean.payload) + 4


def test_symbols_past_the_last_ans_word_are_defined_not_an_error():
    """Spec §9.3: the rANS stream has no end marker. Symbol 0 (value −L) coded on an empty
    coder emits no word, so a valid payload may hold symbols after its words run out."""
    from apca import _rans

    data = _rans.encode_blocks([np.array([1, -3, -3, -3, -3, -3])])
    assert data.hex() == "040300e00300048000"  # H = 4, L = 3, model word, then one word
    out = _rans.decode_blocks(data, [6], what="T", offset=0)
    np.testing.assert_array_equal(out[0], [1, -3, -3, -3, -3, -3])
    assert _rans.encode_blocks([np.full(5, -3)]).hex() == "040300e003"  # no words at all


def test_faces_chunk_with_no_triangles_must_hold_no_codes():
    """Spec §9.3: with T = 0 a FACES chunk may be present (it holds 0 codes); in codec 2 too."""
    minor, chunks = unpack(ALL)
    head = msgpack.unpackb(chunks[0].payload)
    head["T"] = 0
    empty = encode_ints(np.zeros(0, np.int64))
    for payload, ok in ((empty, True), (chunks[6].payload, False)):
        out = [Chunk(_container.HEAD, msgpack.packb(head))] + [
            Chunk(c.type, payload if c.type == _container.FACES else c.payload, c.required)
            for c in chunks[1:]
        ]
        if ok:
            # an empty face list, as the codec-1 path decodes it
            assert apca.decode(pack(out, minor=minor)).faces.shape == (0, 3)
        else:
            with pytest.raises(apca.ApcaFormatError, match="FACES: zstd frame declares"):
                apca.decode(pack(out, minor=minor))


def test_worked_escape_block_is_the_vectors_bytes():
    """Spec §11.1 walks the first bytes of escape_2.apca's COEFFS payload."""
    data = (pathlib.Path(__file__).parents[1] / "spec" / "vectors" / "escape_2.apca").read_bytes()
    block = SPEC[SPEC.index("### 11.1") : SPEC.index("## 12.")]
    start, stop = map(int, re.search(r"payload at bytes (\d+)\.\.(\d+)", block).groups())
    coeffs = next(c for c in unpack(data)[1] if c.type == _container.COEFFS)
    assert (coeffs.offset, coeffs.offset + len(coeffs.payload) - 1) == (start, stop)
    spec_hex = " ".join(re.findall(r"^    ((?:[0-9a-f]{2}(?: |$))+)", block, re.M)).split()
    assert len(spec_hex) == 21 and data[start : start + 21].hex(" ").split() == spec_hex


def test_spec_row_scale_table_is_the_decoders_two_to_the_minus_e_over_8():
    """Spec §5.1: X(e) = R[e mod 8] · 2^(−⌊e/8⌋) for every exponent the format allows."""
    from apca._quantisation import dequantise_model

    text = SPEC[SPEC.index("R[0..7] =") :]
    r = [float.fromhex(h) for h in re.findall(r"0x1(?:\.[0-9a-f]+)?p[+-]\d+", text)[:8]]
    e = np.arange(513)
    steps = {"mean": 1.0, "bases": [1.0, 1.0, 1.0], "coeffs": [1.0] * 3}
    ones = [np.ones((513, 1), np.int64), np.zeros((0, 1), np.int64), np.zeros((0, 1), np.int64)]
    _, bases, _, _ = dequantise_model(
        np.zeros((1, 3)), ones, [e, e[:0], e[:0]], [np.zeros((1, 0))] * 3, None, steps
    )
    np.testing.assert_array_equal(bases[0][:, 0], np.array(r)[e % 8] * 2.0 ** -(e // 8))


def _with_flags_and_payloads(data: bytes, flags=None, payloads=None) -> bytes:
    minor, chunks = unpack(data)
    out = []
    for c in chunks:
        required = (flags or {}).get(c.type, c.required)
        out.append(Chunk(c.type, (payloads or {}).get(c.type, c.payload), required))
    return pack(out, minor=minor)


def test_a_known_chunk_with_its_required_flag_cleared_is_refused():
    frames, faces = jaxsimp.procedural_animation(n_frames=8, rings=5, segments=4)
    data = apca.encode(frames, faces=faces, kg=1.0)
    want = apca.decode_frames(apca.decode(data))
    for ctype in (_container.HEAD, _container.MEAN, _container.BASES, _container.COEFFS):
        name = _container.CHUNK_NAMES[ctype]
        with pytest.raises(apca.ApcaFormatError, match=f"{name} has its required flag clear"):
            apca.decode(_with_flags_and_payloads(data, flags={ctype: False}))
    # HEAD predict 1 here: the mean and bases cannot be decoded without FACES.
    with pytest.raises(apca.ApcaFormatError, match="FACES has its required flag clear with"):
        apca.info(_with_flags_and_payloads(data, flags={_container.FACES: False}))
    # A set flag where §3 says clear is valid.
    meta = apca.encode(frames, faces=faces, kg=1.0, metadata={"a": 1})
    same = apca.decode(_with_flags_and_payloads(meta, flags={_container.META: True}))
    np.testing.assert_array_equal(apca.decode_frames(same), want)


def _varint(n: int, size: int | None = None) -> bytes:
    """LEB128 of n in `size` bytes (zero groups after the last significant one: non-minimal)."""
    groups = []
    while True:
        groups.append(n & 0x7F)
        n >>= 7
        if not n:
            break
    groups += [0] * ((size or len(groups)) - len(groups))
    return bytes([g | 0x80 for g in groups[:-1]] + [groups[-1]])


def test_varints_may_be_padded_but_not_longer_than_6_bytes_or_above_32_bits():
    assert _varint(5, 2) == b"\x85\x00" and _varint(300) == b"\xac\x02"
    frames, faces = jaxsimp.procedural_animation(n_frames=8, rings=5, segments=4)
    data = apca.encode(frames, faces=faces, kg=1.0)
    want = apca.decode_frames(apca.decode(data))
    minor, chunks = unpack(data)
    (mean,) = [c.payload for c in chunks if c.type == _container.MEAN]
    # The payload opens with the varint H, the size of its block header area.
    h, at = 0, 0
    while mean[at] & 0x80:
        h |= (mean[at] & 0x7F) << (7 * at)
        at += 1
    h |= mean[at] << (7 * at)
    rest = mean[at + 1 :]
    padded = _varint(h, 6) + rest
    got = apca.decode(_with_flags_and_payloads(data, payloads={_container.MEAN: padded}))
    np.testing.assert_array_equal(apca.decode_frames(got), want)
    seven = _varint(h, 7) + rest
    with pytest.raises(apca.ApcaFormatError, match="overlong varint"):
        apca.decode(_with_flags_and_payloads(data, payloads={_container.MEAN: seven}))
    big = _varint(h + (1 << 32)) + rest
    with pytest.raises(apca.ApcaFormatError, match="exceeds 32 bits"):
        apca.decode(_with_flags_and_payloads(data, payloads={_container.MEAN: big}))
