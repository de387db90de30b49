"""PC2 and MDD point caches: headers checked against the file size, frames read whole with
np.fromfile or streamed with np.memmap, written in bounded blocks.

Both layouts are checked against the Blender add-ons io_export_pc2.py and io_shape_mdd, which
read and write them.

PC2 (Point Cache 2, 3ds Max / Blender / Maya), little-endian::

    offset  type                        field
    0       char[12]                    magic b"POINTCACHE2\\0"
    12      int32                       file version, 1
    16      int32                       numPoints (V)
    20      float32                     startFrame (in frames)
    24      float32                     sampleRate: frames between samples (e.g. 1.0), not Hz
    28      int32                       numSamples (F)
    32      float32[numSamples][V][3]   positions

PC2 has no time unit, so ``Animation.fps`` is None for PC2; the reader returns the samples
as frames and ignores startFrame / sampleRate. The writer stores startFrame = the number of
the first frame written (0.0 unless a later range is written, e.g. 10.0 for frames 10-19) and
sampleRate 1.0.

MDD (LightWave Motion Designer), big-endian, no magic::

    offset  type                        field
    0       int32                       numFrames (F)
    4       int32                       numPoints (V)
    8       float32[F]                  time of each frame in seconds
    8+4F    float32[F][V][3]            positions

The writer stores times (start + i) / fps (i = 0 ... F-1), start being the number of the
first frame written (0 for a whole clip, as Blender does; 10 for frames 10-19). The reader
derives fps from evenly spaced times: 1 / step, snapped to 3 decimals when that lies within
float32 rounding (24, 25, 29.97 come back exactly); None for a single frame or uneven times.
Blender's optional "rest frame" is an ordinary first frame in the file and is read as one.
"""

from __future__ import annotations

import io
import os
import pathlib
import struct
from collections.abc import Iterator

import numpy as np

from ._errors import ApcaError
from ._files import Animation, check_frames, opening

PC2_MAGIC = b"POINTCACHE2\0"
PC2_VERSION = 1
PC2_HEADER = struct.Struct("<12siiffi")
MDD_HEADER = struct.Struct(">ii")
_WRITE_BLOCK_FLOATS = 1 << 22  # 16 MiB per write: bounded extra memory for the byte-swapped copy


def cache_layout(path: pathlib.Path, kind: str) -> tuple[int, int, int, str, float | None]:
    """Validate a PC2/MDD header and file size; return (F, V, data offset, dtype, fps)."""
    with opening(path) as f:
        size = os.fstat(f.fileno()).st_size
        header = PC2_HEADER if kind == "pc2" else MDD_HEADER
        head = f.read(header.size)
    if kind == "pc2" and head[:12] != PC2_MAGIC[: len(head)]:
        raise ApcaError(f"{path}: not a PC2 file: magic {head[:12]!r}, expected {PC2_MAGIC!r}")
    if len(head) < header.size:
        raise ApcaError(
            f"{path}: truncated {kind.upper()} header: expected {header.size} bytes, got "
            f"{len(head)}"
        )
    if kind == "pc2":
        _, version, n_vertices, _, _, n_frames = PC2_HEADER.unpack(head)
        if version != PC2_VERSION:
            raise ApcaError(f"{path}: unsupported PC2 version {version}, expected {PC2_VERSION}")
        offset, dtype = PC2_HEADER.size, "<f4"
    else:
        n_frames, n_vertices = MDD_HEADER.unpack(head)
        offset, dtype = MDD_HEADER.size + 4 * n_frames, ">f4"
    if n_frames < 0 or n_vertices < 0:
        raise ApcaError(
            f"{path}: corrupt {kind.upper()} header: {n_frames} frames of {n_vertices} points"
        )
    expected = offset + 12 * n_frames * n_vertices
    if size != expected:
        problem = "truncated" if size < expected else "trailing bytes"
        raise ApcaError(
            f"{path}: {problem}: header says {n_frames} frames of {n_vertices} points, "
            f"expected {expected} bytes, got {size}"
        )
    if n_frames == 0 or n_vertices == 0:
        raise ApcaError(f"{path}: empty animation: {n_frames} frames, {n_vertices} vertices")
    fps = None
    if kind == "mdd":
        fps = _mdd_fps(np.fromfile(path, dtype=">f4", count=n_frames, offset=MDD_HEADER.size))
    return n_frames, n_vertices, offset, dtype, fps


def _mdd_fps(times: np.ndarray) -> float | None:
    if times.size < 2 or not np.isfinite(times).all():
        return None
    steps = np.diff(times.astype(np.float64))
    step = (float(times[-1]) - float(times[0])) / (times.size - 1)
    if not (np.isfinite(step) and step > 0) or np.abs(steps - step).max() > 1e-3 * step:
        return None
    fps = 1.0 / step
    snapped = round(fps, 3)
    return snapped if abs(snapped - fps) <= 4 * np.finfo(np.float32).eps * fps else fps


def read_cache(path: pathlib.Path, kind: str) -> Animation:
    n_frames, n_vertices, offset, dtype, fps = cache_layout(path, kind)
    data = np.fromfile(path, dtype=dtype, count=n_frames * n_vertices * 3, offset=offset)
    if not data.dtype.isnative:  # swap in place: no second copy of a large cache
        data = data.byteswap(inplace=True).view(data.dtype.newbyteorder())
    frames = data.astype(np.float32, copy=False).reshape(n_frames, n_vertices, 3)
    check_frames(frames, path)
    return Animation(frames=frames, faces=None, fps=fps)


def write_blocks(f: io.BufferedIOBase, header: bytes, frames: np.ndarray, dtype: str) -> None:
    f.write(header)
    flat = frames.reshape(-1)
    for start in range(0, flat.size, _WRITE_BLOCK_FLOATS):
        f.write(flat[start : start + _WRITE_BLOCK_FLOATS].astype(dtype).tobytes())


def iter_cache_chunks(path: pathlib.Path, kind: str, chunk_frames: int) -> Iterator[np.ndarray]:
    """float32 [f, V, 3] blocks of a PC2/MDD file through a memory map, each checked."""
    n_frames, n_vertices, offset, dtype, _ = cache_layout(path, kind)
    data = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=(n_frames, n_vertices, 3))
    for start in range(0, n_frames, chunk_frames):
        block = np.asarray(data[start : start + chunk_frames], dtype=np.float32)
        check_frames(block, path, first=start)
        yield block


def write_cache(
    f: io.BufferedIOBase, kind: str, frames: np.ndarray, fps: float, *, start: float = 0.0
) -> None:
    """A PC2 (startFrame `start`, one sample per frame) or MDD (times (start + i) / fps) file of
    `frames` [F, V, 3]; `start` is the number of the first frame, e.g. 10.0 for frames 10-19."""
    if kind == "pc2":
        header = PC2_HEADER.pack(
            PC2_MAGIC, PC2_VERSION, frames.shape[1], start, 1.0, frames.shape[0]
        )
        write_blocks(f, header, frames, "<f4")
    else:
        frame_numbers = start + np.arange(frames.shape[0], dtype=np.float64)
        times = (frame_numbers / fps).astype(">f4").tobytes()
        header = MDD_HEADER.pack(frames.shape[0], frames.shape[1]) + times
        write_blocks(f, header, frames, ">f4")
