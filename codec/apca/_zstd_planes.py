"""The lossless stage: signed integer arrays <-> bytes (codec 1, "zstd byte planes").

Encode: zigzag each int32 value (u = 2v for v ≥ 0, −2v − 1 for v < 0), split the uint32 values
into four byte planes (all least-significant bytes first, then the next, ...), compress the
4·n bytes as one zstd frame. Small residuals leave the upper planes zero, which zstd removes.
Decode is bounded: the expected value count comes from the header (itself bounded by the
payload's size, spec §9.1), a frame that declares another content size is refused before
anything is allocated, and zstd may not produce more than 4·n bytes. The payload is exactly
one frame: bytes after it (a second frame, padding) are refused (spec §9.3).
"""

from __future__ import annotations

import numpy as np
import zstandard

from . import _container
from ._errors import ApcaFormatError

_LEVEL = 19  # deterministic for a given zstandard version; encode time is dominated by PCA


def encode_ints(values: np.ndarray, *, level: int = _LEVEL) -> bytes:
    """Compress an integer array (any shape, C order) whose values fit in int32; `level` other
    than the default only for trials (what the encoder writes is coded at `_LEVEL`)."""
    v = np.ascontiguousarray(values, dtype=np.int64).ravel()
    if v.size and (v.min() < -(2**31) or v.max() > 2**31 - 1):
        raise ValueError(f"values must fit in int32, got range [{v.min()}, {v.max()}]")
    u = ((v << 1) ^ (v >> 63)).astype("<u4")
    planes = u.view(np.uint8).reshape(-1, 4).T.tobytes()
    return zstandard.ZstdCompressor(
        level=level, write_content_size=True, write_checksum=False
    ).compress(planes)


def decode_ints(payload: bytes, count: int, *, what: str, offset: int) -> np.ndarray:
    """Inverse of `encode_ints` for exactly `count` values; int64 [count]."""
    if not 0 <= count <= _container.MAX_VALUES:
        raise ApcaFormatError(
            f"{what}: value count {count} outside [0, {_container.MAX_VALUES}]", offset=offset
        )
    try:
        # python-zstandard allocates a frame's declared content size whatever max_output_size
        # says, so a declared size is checked first: output never exceeds 4·count bytes.
        declared = zstandard.frame_content_size(payload)
        if declared not in (-1, 4 * count):
            raise ApcaFormatError(
                f"{what}: zstd frame declares {declared} decoded bytes, expected {4 * count}",
                offset=offset,
            )
        raw = zstandard.ZstdDecompressor().decompress(
            payload, max_output_size=4 * count, allow_extra_data=False
        )
    except zstandard.ZstdError as err:
        end = _frame_end(payload, 4 * count)
        if end is not None:
            raise ApcaFormatError(
                f"{what}: {len(payload) - end} bytes after the zstd frame (the payload must be "
                "exactly one frame)",
                offset=offset + end,
            ) from err
        raise ApcaFormatError(
            f"{what}: entropy-coded stream is corrupt ({err})", offset=offset
        ) from err
    if len(raw) != 4 * count:
        raise ApcaFormatError(
            f"{what}: expected {4 * count} decoded bytes, got {len(raw)}", offset=offset
        )
    u = np.frombuffer(raw, np.uint8).reshape(4, count).T.copy().view("<u4").ravel().astype(np.int64)
    return (u >> 1) ^ -(u & 1)


def _frame_end(payload: bytes, limit: int) -> int | None:
    """Where the payload's first zstd frame ends, when that frame is whole and decodes to at
    most `limit` bytes but bytes follow it (spec §9.3); None when the frame itself is bad."""
    try:
        zstandard.ZstdDecompressor().decompress(
            payload, max_output_size=limit, allow_extra_data=True
        )
        reader = zstandard.ZstdDecompressor().decompressobj()
        reader.decompress(payload)  # bounded: the same first frame decoded just above
    except zstandard.ZstdError:
        return None
    return len(payload) - len(reader.unused_data) if reader.eof else None
