"""Framing of a .apca file: a 20-byte preamble, a msgpack chunk table, then chunk payloads.

The container knows nothing of what chunks mean; `_decode.py` interprets them. Every byte of a
file is covered by a CRC-32: the preamble and table by the table CRC, each payload by its own.
"""

from __future__ import annotations

import dataclasses
import zlib

import msgpack

from . import _layout as L
from ._errors import ApcaFormatError, ApcaVersionError


@dataclasses.dataclass(frozen=True)
class Chunk:
    """One chunk: type id, required flag and payload bytes (and, once parsed, its file offset)."""

    type: int
    payload: bytes
    required: bool = True
    offset: int = dataclasses.field(default=0, compare=False)


def pack(chunks: list[Chunk], *, minor: int = L.MINOR) -> bytes:
    """Frame `chunks` (in order) into the bytes of a .apca file of version 1.`minor`."""
    table = msgpack.packb(
        [
            [c.type, L.CHUNK_REQUIRED if c.required else 0, len(c.payload), zlib.crc32(c.payload)]
            for c in chunks
        ]
    )
    total = L.PREAMBLE_SIZE + len(table) + sum(len(c.payload) for c in chunks)
    if total > L.MAX_FILE_SIZE:
        raise ApcaFormatError(
            f"file would be {total} bytes, over the format limit of {L.MAX_FILE_SIZE}"
        )
    head = L.PREAMBLE.pack(L.MAGIC, L.MAJOR, minor, 0, total, len(table), 0)[:16]
    crc = zlib.crc32(table, zlib.crc32(head))
    return head + crc.to_bytes(4, "little") + table + b"".join(c.payload for c in chunks)


def parse_preamble(data: bytes) -> tuple[int, int, int, int]:
    """Check magic and version; return (minor, flags, total_length, table_length)."""
    if len(data) < L.PREAMBLE_SIZE:
        raise ApcaFormatError(
            f"file is {len(data)} bytes, expected at least the {L.PREAMBLE_SIZE}-byte preamble",
            offset=len(data),
        )
    magic, major, minor, flags, total, table_len, _ = L.PREAMBLE.unpack_from(data)
    if magic != L.MAGIC:
        raise ApcaFormatError(f"bad magic: expected {L.MAGIC!r}, got {magic!r}", offset=0)
    if major != L.MAJOR:
        raise ApcaVersionError(
            f"unsupported .apca major version {major}.{minor}; this decoder reads {L.MAJOR}.x"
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
    if table_len > min(L.MAX_TABLE_SIZE, len(data) - L.PREAMBLE_SIZE):
        raise ApcaFormatError(
            f"chunk table length {table_len} exceeds the {len(data) - L.PREAMBLE_SIZE} bytes after the preamble",
            offset=12,
        )
    end = L.PREAMBLE_SIZE + table_len
    crc = zlib.crc32(data[L.PREAMBLE_SIZE : end], zlib.crc32(data[:16]))
    stored = int.from_bytes(data[16:20], "little")
    if crc != stored:
        raise ApcaFormatError(
            f"preamble/table CRC-32 mismatch: stored {stored:#010x}, computed {crc:#010x}",
            offset=16,
        )
    if flags & ~L.KNOWN_FLAGS:
        raise ApcaFormatError(f"reserved preamble flags set: {flags:#06x}", offset=6)
    table = _unpack_table(data[L.PREAMBLE_SIZE : end])
    chunks = []
    offset = end
    for i, (ctype, cflags, length, ccrc) in enumerate(table):
        if length > len(data) - offset:
            raise ApcaFormatError(
                f"chunk {i} (type {ctype}) needs {length} bytes, {len(data) - offset} remain",
                offset=offset,
            )
        payload = data[offset : offset + length]
        if zlib.crc32(payload) != ccrc:
            raise ApcaFormatError(
                f"chunk {i} (type {ctype}) CRC-32 mismatch: stored {ccrc:#010x}, computed {zlib.crc32(payload):#010x}",
                offset=offset,
            )
        chunks.append(Chunk(ctype, payload, bool(cflags & L.CHUNK_REQUIRED), offset))
        offset += length
    if offset != len(data):
        raise ApcaFormatError(
            f"{len(data) - offset} trailing bytes after the last chunk", offset=offset
        )
    return minor, chunks


def _unpack_table(raw: bytes) -> list[tuple[int, int, int, int]]:
    try:
        table = msgpack.unpackb(
            raw,
            max_array_len=L.MAX_CHUNKS,
            max_map_len=0,
            max_str_len=0,
            max_bin_len=0,
            max_ext_len=0,
        )
    except (ValueError, msgpack.UnpackException) as err:
        raise ApcaFormatError(
            f"chunk table is not valid msgpack: {err}", offset=L.PREAMBLE_SIZE
        ) from err
    if not isinstance(table, list):
        raise ApcaFormatError(
            f"chunk table must be a msgpack array, got {type(table).__name__}",
            offset=L.PREAMBLE_SIZE,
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
                offset=L.PREAMBLE_SIZE,
            )
        entries.append(tuple(entry))
    return entries
