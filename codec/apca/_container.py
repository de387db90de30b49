"""The container of a .apca file (spec/apca.md §2–4): byte constants, framing, HEAD schema.

A file is a 20-byte preamble, a msgpack chunk table, then the chunk payloads; every byte is
covered by a CRC-32 (the preamble and table by the table CRC, each payload by its own). The
HEAD chunk is a msgpack map: `head_map` writes it and `parse_head` checks every field and range
of it, so the schema lives in one place. What the other chunks mean is the lossless stage's
business (`_zstd_planes`, `_payloads`). tests/test_container.py checks the spec's tables
against the constants here.
"""

from __future__ import annotations

import dataclasses
import struct
import zlib
from typing import Any

import msgpack
import numpy as np

from ._errors import ApcaFormatError, ApcaVersionError

MAGIC = b"APCA"
MAJOR = 1
MINOR = 6

# Preamble: magic, major, minor, flags, total length, table length, table CRC-32 (little-endian).
PREAMBLE = struct.Struct("<4sBBHIII")
PREAMBLE_SIZE = PREAMBLE.size  # 20 bytes
KNOWN_FLAGS = 0x0000  # every preamble flag bit is reserved in 1.0

# Chunk table entry flags.
CHUNK_REQUIRED = 0x01

# Chunk type ids.
HEAD = 1
MEAN = 2
BASES = 3
COEFFS = 4
AFFINE = 5
FACES = 6
META = 7
SKIN = 8  # 1.4: bone indices and weights (spec §6.7)
JOINTS = 9  # 1.4: per-frame joint rotations and translations (spec §6.7)
CHUNK_NAMES = {
    HEAD: "HEAD",
    MEAN: "MEAN",
    BASES: "BASES",
    COEFFS: "COEFFS",
    AFFINE: "AFFINE",
    FACES: "FACES",
    META: "META",
    SKIN: "SKIN",
    JOINTS: "JOINTS",
}
MINOR_OF_SKIN = 4  # HEAD.skin, SKIN and JOINTS
MINOR_OF_SKIN_TREE = 5  # HEAD.skin.tree: a joint hierarchy and local tracks in JOINTS (1 or 2)
MINOR_OF_SKIN_KEYS = 6  # HEAD.skin.keys: keyframed local tracks, JOINTS residuals per component

# Lossless-stage codec ids (HEAD key "entropy").
ENTROPY_ZSTD_PLANES = 1
ENTROPY_ANS_BLOCKS = 2  # 1.1: rANS blocks with prediction (spec §6.3)
ENTROPY_ANS_CONTEXT = 3  # 1.2: codec 2 with parent contexts and sign-skewed models (spec §6.5)
ANS_CODECS = (ENTROPY_ANS_BLOCKS, ENTROPY_ANS_CONTEXT)

# FACES codecs of entropy codecs 2 and 3 (HEAD key "faces"; absent: chain differences).
FACES_CHAIN = 1  # 1.1: chain differences, zstd byte planes (spec §6.4)
FACES_TRAVERSAL = 2  # 1.3: gate traversal in the file's vertex numbering (spec §6.6)
FACES_REORDERED = 3  # 1.3: the same, vertices numbered in traversal order (encode `reorder`)
FACES_SWEEP = 4  # 1.5: vertex sweep in the file's vertex numbering (spec §6.6.1)
FACES_CODECS = (FACES_CHAIN, FACES_TRAVERSAL, FACES_REORDERED, FACES_SWEEP)
MINOR_OF_FACES_SWEEP = 5
MINOR_OF_FACES = {
    FACES_CHAIN: 0,
    FACES_TRAVERSAL: 3,
    FACES_REORDERED: 3,
    FACES_SWEEP: MINOR_OF_FACES_SWEEP,
}

# Spatial predictors of entropy codec 2 (HEAD key "predict").
PREDICT_INDEX = 0
PREDICT_MESH = 1

# Implementation limits of this decoder (format limits are those of the u32 fields).
MAX_FILE_SIZE = 2**32 - 1
MAX_TABLE_SIZE = 1 << 16
MAX_CHUNKS = 256
MAX_FRAMES = 1 << 24
MAX_VERTICES = 1 << 26
MAX_BASES_PER_AXIS = 4096
MAX_FACES = 1 << 27
MAX_VALUES = 1 << 31  # integers in one entropy-coded stream
# Decoded-size bound of one integer stream (spec §9, normative): HEAD may promise a stream at
# most STREAM_RATIO decoded bytes (CODE_BYTES per code) per payload byte plus STREAM_SLACK.
CODE_BYTES = 4
STREAM_RATIO = 1 << 16
STREAM_SLACK = 1 << 20
_HEAD_MAX = 1 << 16  # bytes of the HEAD msgpack map
_META_MAX = 1 << 24
# Chunk ids by name, and the minor version each entropy codec's files carry: codec 1 files are
# exactly format 1.0 and codec 2 files 1.1, so that older decoders still read them.
CHUNK_IDS = {name: ctype for ctype, name in CHUNK_NAMES.items()}
MINOR_OF_CODEC = {ENTROPY_ZSTD_PLANES: 0, ENTROPY_ANS_BLOCKS: 1, ENTROPY_ANS_CONTEXT: 2}


@dataclasses.dataclass(frozen=True)
class Chunk:
    """One chunk: type id, required flag and payload bytes (and, once parsed, its file offset)."""

    type: int
    payload: bytes
    required: bool = True
    offset: int = dataclasses.field(default=0, compare=False)


def pack(chunks: list[Chunk], *, minor: int = MINOR) -> bytes:
    """Frame `chunks` (in order) into the bytes of a .apca file of version 1.`minor`."""
    table = msgpack.packb(
        [
            [c.type, CHUNK_REQUIRED if c.required else 0, len(c.payload), zlib.crc32(c.payload)]
            for c in chunks
        ]
    )
    total = PREAMBLE_SIZE + len(table) + sum(len(c.payload) for c in chunks)
    if total > MAX_FILE_SIZE:
        raise ApcaFormatError(
            f"file would be {total} bytes, over the format limit of {MAX_FILE_SIZE}"
        )
    head = PREAMBLE.pack(MAGIC, MAJOR, minor, 0, total, len(table), 0)[:16]
    crc = zlib.crc32(table, zlib.crc32(head))
    return head + crc.to_bytes(4, "little") + table + b"".join(c.payload for c in chunks)


def parse_preamble(data: bytes) -> tuple[int, int, int, int]:
    """Check magic and version; return (minor, flags, total_length, table_length)."""
    if len(data) < PREAMBLE_SIZE:
        raise ApcaFormatError(
            f"file is {len(data)} bytes, expected at least the {PREAMBLE_SIZE}-byte preamble",
            offset=len(data),
        )
    magic, major, minor, flags, total, table_len, _ = PREAMBLE.unpack_from(data)
    if magic != MAGIC:
        raise ApcaFormatError(f"bad magic: expected {MAGIC!r}, got {magic!r}", offset=0)
    if major != MAJOR:
        raise ApcaVersionError(
            f"unsupported .apca major version {major}.{minor}; this decoder reads {MAJOR}.x"
        )
    return minor, flags, total, table_len


def unpack(data: bytes) -> tuple[int, list[Chunk]]:
    """Validate the framing of `data`; return (minor version, chunks in file order)."""
    data = bytes(data)
    minor, flags, total, table_len = parse_preamble(data)
    if total != len(data):
        raise ApcaFormatError(
            f"total length field says {total} bytes, file has {len(data)}", offset=8
        )
    if table_len > min(MAX_TABLE_SIZE, len(data) - PREAMBLE_SIZE):
        raise ApcaFormatError(
            f"chunk table length {table_len} exceeds the {len(data) - PREAMBLE_SIZE} bytes after "
            "the preamble",
            offset=12,
        )
    end = PREAMBLE_SIZE + table_len
    crc = zlib.crc32(data[PREAMBLE_SIZE:end], zlib.crc32(data[:16]))
    stored = int.from_bytes(data[16:20], "little")
    if crc != stored:
        raise ApcaFormatError(
            f"preamble/table CRC-32 mismatch: stored {stored:#010x}, computed {crc:#010x}",
            offset=16,
        )
    if flags & ~KNOWN_FLAGS:
        raise ApcaFormatError(f"reserved preamble flags set: {flags:#06x}", offset=6)
    table = _unpack_table(data[PREAMBLE_SIZE:end])
    chunks = []
    offset = end
    for i, (ctype, cflags, length, ccrc) in enumerate(table):
        name = f"{chunk_name(ctype)} (chunk {i})"
        if length > len(data) - offset:
            raise ApcaFormatError(
                f"{name} needs {length} bytes, {len(data) - offset} remain", offset=offset
            )
        payload = data[offset : offset + length]
        if zlib.crc32(payload) != ccrc:
            raise ApcaFormatError(
                f"{name} CRC-32 mismatch: stored {ccrc:#010x}, computed "
                f"{zlib.crc32(payload):#010x}",
                offset=offset,
            )
        chunks.append(Chunk(ctype, payload, bool(cflags & CHUNK_REQUIRED), offset))
        offset += length
    if offset != len(data):
        raise ApcaFormatError(
            f"{len(data) - offset} trailing bytes after the last chunk", offset=offset
        )
    return minor, chunks


def chunk_name(ctype: int) -> str:
    """The spec's name of a chunk type (§3), e.g. "BASES"; "type 9" for an unknown one."""
    return CHUNK_NAMES.get(ctype, f"type {ctype}")


def _unpack_table(raw: bytes) -> list[tuple[int, int, int, int]]:
    try:
        table = msgpack.unpackb(
            raw,
            max_array_len=MAX_CHUNKS,
            max_map_len=0,
            max_str_len=0,
            max_bin_len=0,
            max_ext_len=0,
        )
    except (ValueError, msgpack.UnpackException) as err:
        raise ApcaFormatError(
            f"chunk table is not valid msgpack: {err}", offset=PREAMBLE_SIZE
        ) from err
    if not isinstance(table, list):
        raise ApcaFormatError(
            f"chunk table must be a msgpack array, got {type(table).__name__}",
            offset=PREAMBLE_SIZE,
        )
    entries = []
    for i, entry in enumerate(table):
        if not (
            isinstance(entry, list)
            and len(entry) == 4
            and all(type(v) is int and 0 <= v < 2**32 for v in entry)
        ):
            raise ApcaFormatError(
                f"chunk table entry {i} must be 4 unsigned 32-bit integers, got {entry!r}",
                offset=PREAMBLE_SIZE,
            )
        entries.append(tuple(entry))
    return entries


# -- the HEAD schema (spec/apca.md §4): written by `head_map`, checked by `parse_head` ---------


@dataclasses.dataclass(frozen=True)
class Envelope:
    """What a file holds besides the coded model: rate, faces, user metadata, stored targets."""

    fps: float  # HEAD.fps
    n_faces: int = 0  # HEAD.T
    faces: bytes | None = None  # FACES payload
    faces_required: bool = False  # FACES is required where the decoder predicts over the mesh
    faces_codec: int = FACES_CHAIN  # HEAD.faces (written only when not FACES_CHAIN)
    meta: bytes | None = None  # META payload (msgpack map)
    params: dict[str, Any] = dataclasses.field(default_factory=dict)  # extra HEAD.encoder entries


def head_map(
    envelope: Envelope,
    *,
    n_frames: int,
    n_vertices: int,
    ks,
    affine: bool,
    entropy: int,
    steps: dict[str, Any],
    params: dict[str, Any],
    predict: int | None = None,
    predict_w: int | None = None,
    skin: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The HEAD map of a file (key order fixed: it is part of the bytes)."""
    extra = {} if predict is None else {"predict": predict, "predict_w": predict_w}
    if envelope.faces_codec != FACES_CHAIN:
        extra["faces"] = envelope.faces_codec
    if skin is not None:
        extra["skin"] = skin
    return {
        "F": n_frames,
        "V": n_vertices,
        "T": envelope.n_faces,
        "k": list(ks),
        "fps": envelope.fps,
        "affine": affine,
        "entropy": entropy,
        **extra,
        "steps": steps,
        "encoder": dict(params, **envelope.params),
    }


def file_bytes(envelope: Envelope, *, streams: dict[str, bytes], **head) -> bytes:
    """A whole file: HEAD (`head_map(envelope, **head)`), the model chunks `streams` (by name:
    MEAN, BASES, COEFFS, AFFINE, and with HEAD.skin SKIN and JOINTS), then FACES and META from
    the envelope."""
    fields = head_map(envelope, **head)
    tree = "tree" in fields.get("skin", {})
    if tree and not fields["affine"]:  # 1.5: the zero steps of no track are implied
        fields["steps"] = {k: v for k, v in fields["steps"].items() if k not in ("lin", "trans")}
    # 1.5 (a hierarchy's files only, so older files keep their bytes): each float in its
    # shortest exact msgpack form.
    chunks = [
        Chunk(HEAD, pack_shortest(fields) if tree else msgpack.packb(fields, use_bin_type=True))
    ]
    chunks += [
        Chunk(CHUNK_IDS[name], streams[name])
        for name in ("MEAN", "BASES", "COEFFS", "AFFINE", "SKIN", "JOINTS")
        if name in streams
    ]
    if envelope.faces is not None:
        chunks.append(Chunk(FACES, envelope.faces, required=envelope.faces_required))
    if envelope.meta is not None:
        chunks.append(Chunk(META, envelope.meta, required=False))
    check_stream_sizes(fields, {c.type: (c.payload, 0) for c in chunks}, writing=True)
    minor = max(MINOR_OF_CODEC[fields["entropy"]], MINOR_OF_FACES[envelope.faces_codec])
    if "skin" in fields:
        minor = max(minor, MINOR_OF_SKIN_TREE if "tree" in fields["skin"] else MINOR_OF_SKIN)
        if "keys" in fields["skin"]:
            minor = max(minor, MINOR_OF_SKIN_KEYS)
    return pack(chunks, minor=minor)


def pack_shortest(value: Any) -> bytes:
    """msgpack bytes of `value` (maps, arrays, and what msgpack.packb writes) with every float
    as a float 32 where that is exact, else a float 64 (§4 allows both)."""
    if isinstance(value, dict):
        n = len(value)
        head = bytes([0x80 | n]) if n < 16 else b"\xde" + struct.pack(">H", n)
        return head + b"".join(pack_shortest(k) + pack_shortest(v) for k, v in value.items())
    if isinstance(value, (list, tuple)):
        n = len(value)
        head = bytes([0x90 | n]) if n < 16 else b"\xdc" + struct.pack(">H", n)
        return head + b"".join(pack_shortest(v) for v in value)
    if isinstance(value, float):
        single = struct.pack(">f", value) if np.isfinite(value) and abs(value) < 3e38 else None
        if single is not None and struct.unpack(">f", single)[0] == value:
            return b"\xca" + single
        return b"\xcb" + struct.pack(">d", value)
    return msgpack.packb(value, use_bin_type=True)


def parse_head(payload: bytes, at: int) -> dict[str, Any]:
    """The HEAD map of spec/apca.md §4, every field checked; `at` is its file offset."""
    if len(payload) > _HEAD_MAX:
        raise ApcaFormatError(
            f"HEAD is {len(payload)} bytes, over the limit of {_HEAD_MAX}", offset=at
        )
    try:
        head = msgpack.unpackb(
            payload,
            max_array_len=64,
            max_map_len=64,
            max_str_len=256,
            max_bin_len=0,
            max_ext_len=0,
            strict_map_key=True,
        )
    except (ValueError, msgpack.UnpackException) as err:
        raise ApcaFormatError(f"HEAD is not valid msgpack: {err}", offset=at) from err
    if not isinstance(head, dict):
        raise ApcaFormatError(f"HEAD must be a msgpack map, got {type(head).__name__}", offset=at)

    def field(name, kind, ok, expect):
        value = head.get(name)
        if (
            not isinstance(value, kind)
            or isinstance(value, bool)
            and kind is not bool
            or not ok(value)
        ):
            raise ApcaFormatError(
                f"HEAD field {name!r}: expected {expect}, got {value!r}", offset=at
            )
        return value

    F = field(
        "F",
        int,
        lambda v: 1 <= v <= MAX_FRAMES,
        f"an integer in [1, {MAX_FRAMES}]",
    )
    V = field(
        "V",
        int,
        lambda v: 1 <= v <= MAX_VERTICES,
        f"an integer in [1, {MAX_VERTICES}]",
    )
    field(
        "T",
        int,
        lambda v: 0 <= v <= MAX_FACES,
        f"an integer in [0, {MAX_FACES}]",
    )
    rank = min(F, V, MAX_BASES_PER_AXIS)
    field(
        "k",
        list,
        lambda v: len(v) == 3 and all(type(k) is int and 0 <= k <= rank for k in v),
        f"three integers in [0, {rank}]",
    )
    field("fps", (int, float), lambda v: np.isfinite(v) and v > 0, "a positive number")
    field("affine", bool, lambda v: True, "a boolean")
    field(
        "entropy",
        int,
        lambda v: v in (ENTROPY_ZSTD_PLANES, *ANS_CODECS),
        "entropy codec 1, 2 or 3",
    )
    if head["entropy"] in ANS_CODECS:
        field(
            "predict",
            int,
            lambda v: v in (PREDICT_INDEX, PREDICT_MESH),
            f"predictor {PREDICT_INDEX} or {PREDICT_MESH}",
        )
        field("predict_w", int, lambda v: 0 <= v <= 4, "an integer in [0, 4]")
        if head["predict"] == PREDICT_MESH and head["T"] == 0:
            raise ApcaFormatError("HEAD predict 1 (mesh) needs faces, but T is 0", offset=at)
        if "faces" in head:
            field("faces", int, lambda v: v in FACES_CODECS, f"FACES codec in {FACES_CODECS}")
        if head["entropy"] == ENTROPY_ANS_CONTEXT and head["predict"] != PREDICT_MESH:
            raise ApcaFormatError(
                f"HEAD entropy 3 needs predict 1 (mesh), got predict {head['predict']}", offset=at
            )
    if "skin" in head:
        _check_skin(head, at)
    steps = field("steps", dict, lambda v: True, "a map")

    def step(v):
        return isinstance(v, float) and np.isfinite(v) and v > 0

    for name, n in (("mean", 0), ("bases", 3), ("coeffs", 3), ("lin", 0), ("trans", 0)):
        if name in ("lin", "trans") and name not in steps and not head["affine"]:
            steps[name] = 0.0  # since 1.5 absent without a track: implied zero
        v = steps.get(name)
        good = (
            (isinstance(v, list) and len(v) == 3 and all(step(s) for s in v))
            if n
            else (step(v) or (name in ("lin", "trans") and not head["affine"] and v == 0.0))
        )
        if not good:
            raise ApcaFormatError(
                f"HEAD steps.{name}: expected "
                f"{'3 positive floats' if n else 'a positive float'}, got {v!r}",
                offset=at,
            )
    encoder = head.get("encoder")
    # Informative (the encoder's parameters), but decoders copy it into the record's params.
    if encoder is not None and not (
        isinstance(encoder, dict) and all(isinstance(key, str) for key in encoder)
    ):
        raise ApcaFormatError(
            f"HEAD field 'encoder': expected a map with string keys, got {encoder!r:.80}",
            offset=at,
        )
    return head


def _check_skin(head: dict[str, Any], at: int) -> None:
    """HEAD.skin (spec §4, since 1.4): B, K, q, rot, trans, order, since 1.5 tree, since 1.6
    keys."""
    skin = head["skin"]
    if not isinstance(skin, dict):
        raise ApcaFormatError(f"HEAD field 'skin': expected a map, got {skin!r:.80}", offset=at)
    if head["entropy"] not in ANS_CODECS:
        raise ApcaFormatError(
            f"HEAD skin needs entropy codec 2 or 3, got entropy {head['entropy']}", offset=at
        )
    from ._skin_codec import KEY_ORDERS, MAX_BONES, MAX_INFLUENCES, MAX_WEIGHT_BITS, ORDERS

    orders = KEY_ORDERS if "keys" in skin else ORDERS
    for name, lo, hi in (
        ("B", 1, MAX_BONES),
        ("K", 1, MAX_INFLUENCES),
        ("q", 1, MAX_WEIGHT_BITS),
        ("order", min(orders), max(orders)),
    ):
        v = skin.get(name)
        if type(v) is not int or not lo <= v <= hi:
            raise ApcaFormatError(
                f"HEAD skin.{name}: expected an integer in [{lo}, {hi}], got {v!r}", offset=at
            )
    for name in ("rot", "trans"):
        v = skin.get(name)
        if not (isinstance(v, float) and np.isfinite(v) and v > 0):
            raise ApcaFormatError(
                f"HEAD skin.{name}: expected a positive float, got {v!r}", offset=at
            )
    if "tree" in skin and (type(skin["tree"]) is not int or skin["tree"] not in (1, 2)):
        raise ApcaFormatError(f"HEAD skin.tree: expected 1 or 2, got {skin['tree']!r}", offset=at)
    if "keys" in skin:
        keys, most = skin["keys"], max(head["F"] - 1, 1)
        if "tree" not in skin:
            raise ApcaFormatError("HEAD skin.keys needs skin.tree (a hierarchy)", offset=at)
        if type(keys) is not int or not 1 <= keys <= most:
            raise ApcaFormatError(
                f"HEAD skin.keys: expected a key spacing in [1, {most}] (F − 1), got {keys!r}",
                offset=at,
            )


def stream_codes(head: dict[str, Any]) -> dict[int, int]:
    """The number of codes HEAD makes each integer stream hold (spec §9), by chunk type; AFFINE
    only when HEAD.affine, FACES only when HEAD.T > 0."""
    F, V, T, k = head["F"], head["V"], head["T"], sum(head["k"])
    ans = head["entropy"] in ANS_CODECS  # BASES adds the per-row e and w blocks (§6.4)
    codes = {MEAN: 3 * V, BASES: k * V + (2 * k if ans else 0), COEFFS: F * k}
    if head["affine"]:
        codes[AFFINE] = 12 * F
    if T:
        codes[FACES] = 3 * T
    if "skin" in head:
        skin = head["skin"]
        codes[SKIN] = (2 * skin["K"] - 1) * V
        b = skin["B"]
        # With a hierarchy (1.5): B parents, and 3 rotation codes per bone and frame, not 4.
        tree = skin.get("tree", 0)
        hinge = 3 * (tree == 2)
        if "keys" in skin:  # 1.6: codes of the key frames alone, hinge frames' y and z
            from ._skin_codec import key_frames

            n, hinge = len(key_frames(F, skin["keys"])), 2 * (tree == 2)
        else:
            n = F
        codes[JOINTS] = (4 + hinge) * b + 6 * n * b if tree else 3 * b + 7 * F * b
    return codes


def stream_bound(payload_bytes: int) -> int:
    """The most decoded bytes an integer stream of `payload_bytes` bytes may hold (spec §9)."""
    return STREAM_RATIO * payload_bytes + STREAM_SLACK


def check_stream_sizes(
    head: dict[str, Any], chunks: dict[int, tuple[bytes, int]], *, writing: bool = False
) -> None:
    """Refuse a file whose HEAD (checked by `parse_head`) promises a stream more decoded bytes
    than `stream_bound` of its payload, before anything is allocated for it: decoding n file
    bytes then needs O(n) memory. `chunks` maps chunk types to (payload, file offset); a missing
    chunk is the decoder's to report."""
    for ctype, n in stream_codes(head).items():
        if ctype not in chunks:
            continue
        payload, at = chunks[ctype]
        promised, bound = CODE_BYTES * n, stream_bound(len(payload))
        if promised > bound:
            shape = ", ".join(f"{key} = {head[key]}" for key in ("F", "V", "T", "k"))
            raise ApcaFormatError(
                f"{chunk_name(ctype)}: HEAD ({shape}) promises {promised} decoded bytes "
                f"({n} codes), over the bound of {bound} bytes for its {len(payload)}-byte "
                f"payload ({STREAM_RATIO} per payload byte + {STREAM_SLACK}"
                f"{'; the encoder would write a file that decoders refuse' if writing else ''})",
                offset=None if writing else at,
            )


def parse_meta(payload: bytes, at: int) -> dict[str, Any]:
    """The META chunk: user metadata, a msgpack map with str keys."""
    if len(payload) > _META_MAX:
        raise ApcaFormatError(
            f"META is {len(payload)} bytes, over the limit of {_META_MAX}", offset=at
        )
    try:
        meta = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except (ValueError, msgpack.UnpackException) as err:
        raise ApcaFormatError(f"META is not valid msgpack: {err}", offset=at) from err
    if not isinstance(meta, dict):
        raise ApcaFormatError(f"META must be a msgpack map, got {type(meta).__name__}", offset=at)
    return meta
