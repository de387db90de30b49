"""Readers and writers of animated meshes, one module per format, chosen here from the path.

Formats: ``.npz`` (`_io_npz`), PC2 and MDD point caches (`_io_cache`), per-frame OBJ folders,
glob patterns or single files (`_io_obj`). Vertices are never merged, reordered or rescaled by
any reader or writer. ``iter_animation_chunks`` yields bounded blocks of frames for every
format, so inputs larger than memory can be processed. Writes are atomic (`_files`).
"""

from __future__ import annotations

import dataclasses
import glob
import os
import pathlib
from collections.abc import Iterator

import numpy as np
from jaxtyping import Float

from . import _io_cache, _io_npz
from ._errors import ApcaError
from ._files import (
    Animation,
    AnimationHeader,
    Faces,
    Frames,
    PathLike,
    atomic_write,
    check_faces,
    check_fps,
    check_frames,
)

__all__ = [
    "Animation",
    "AnimationHeader",
    "iter_animation_chunks",
    "read_animation",
    "read_animation_header",
    "write_animation",
]

SUPPORTED = (
    ".npz, .pc2, .mdd, .obj, a folder of .obj files, or a glob pattern such as 'frames/*.obj'"
)


def read_animation(path: PathLike, *, fps: float | int | None = None) -> Animation:
    """Read an animated mesh, choosing the format from the path.

    Args:
        path: a .npz, .pc2 or .mdd file, a .obj file, a folder of .obj files or a glob
            pattern of them (frames ordered by the number in the file name: 2.obj before
            10.obj), e.g. "horse/*.obj".
        fps: frames per second to report instead of what the file stores, e.g. 30.0; None
            keeps the file's rate (None where the format has none).

    Raises:
        ApcaError: one line naming the file and the problem (missing, unknown format, wrong
            magic, truncated, empty, NaN/Inf with its frame, faces out of range, OBJ frames
            that disagree in vertex count or faces).
    """
    fps = check_fps(fps, allow_none=True)
    kind = _kind(path)
    if kind == "obj":
        from ._io_obj import read_obj_frames

        anim = read_obj_frames(path)
    elif kind == "npz":
        anim = _io_npz.read_npz(pathlib.Path(path))
    else:
        anim = _io_cache.read_cache(pathlib.Path(path), kind)
    return anim if fps is None else dataclasses.replace(anim, fps=fps)


def iter_animation_chunks(
    path: PathLike, chunk_frames: int
) -> Iterator[Float[np.ndarray, "f V 3"]]:
    """Yield the frames of an animation file in blocks, without loading it whole.

    Args:
        path: any input of ``read_animation``.
        chunk_frames: frames per block (>= 1), e.g. 64; the last block may be shorter.

    Yields:
        float32 [f, V, 3] blocks in frame order, each checked for NaN/Inf.
    """
    if (
        isinstance(chunk_frames, bool)
        or not isinstance(chunk_frames, (int, np.integer))
        or chunk_frames < 1
    ):
        raise ValueError(f"chunk_frames must be an integer >= 1, got {chunk_frames!r}")
    chunk_frames = int(chunk_frames)
    kind = _kind(path)
    if kind == "obj":
        from ._io_obj import iter_obj_chunks

        yield from iter_obj_chunks(path, chunk_frames)
    elif kind == "npz":
        yield from _io_npz.iter_npz(pathlib.Path(path), chunk_frames)
    else:
        yield from _io_cache.iter_cache_chunks(pathlib.Path(path), kind, chunk_frames)


def read_animation_header(path: PathLike) -> AnimationHeader:
    """Frame and vertex counts, faces and rate of any input of ``read_animation``, reading
    only headers (the first frame of an OBJ sequence): to pair with ``iter_animation_chunks``."""
    kind = _kind(path)
    source = pathlib.Path(path)
    if kind == "obj":
        from ._io_obj import frame_files, parse_obj

        files = frame_files(path)
        mesh = parse_obj(files[0])
        return AnimationHeader(len(files), int(mesh.vertices.shape[0]), mesh.faces, None)
    if kind == "npz":
        n_frames, n_vertices, faces, fps = _io_npz.npz_header(source)
        return AnimationHeader(n_frames, n_vertices, faces, fps)
    n_frames, n_vertices, _, _, fps = _io_cache.cache_layout(source, kind)
    return AnimationHeader(n_frames, n_vertices, None, fps)


def write_animation(
    path: PathLike,
    frames: Frames,
    *,
    faces: Faces | None = None,
    fps: float | int = 24.0,
    start_frame: float | int = 0,
) -> None:
    """Write an animated mesh atomically, choosing the format from the path.

    Args:
        path: a .npz, .pc2 or .mdd file, or a folder (a path ending in "/", an existing
            folder, or a name without suffix) that receives frame_0001.obj, frame_0002.obj, ...
            OBJ coordinates are written with 9 significant digits ('%.9g'), which reads back
            to the identical float32.
        frames: [F, V, 3] vertex positions, any float dtype (stored as float32).
        faces: [T, 3] 0-based triangles; required for OBJ, stored in .npz, ignored by PC2/MDD.
        fps: frames per second (> 0), e.g. 24.0; stored in .npz and as MDD frame times.
        start_frame: number of the first frame, e.g. 10 for frames 10-19 of a clip: MDD times
            are (start_frame + i) / fps, PC2's startFrame is start_frame; .npz and OBJ ignore it.
    """
    fps = check_fps(fps, allow_none=False)
    if (
        isinstance(start_frame, bool)
        or not isinstance(start_frame, (int, float, np.integer, np.floating))
        or not np.isfinite(start_frame)
    ):
        raise ValueError(f"start_frame must be a finite number, e.g. 10, got {start_frame!r}")
    kind = _kind(path, for_write=True)
    target = pathlib.Path(path)
    frames = np.asarray(frames)
    if frames.ndim != 3 or frames.shape[2] != 3:
        raise ValueError(f"frames must have shape [F, V, 3], got {frames.shape}")
    check_frames(frames, f"writing {target}")
    if faces is not None:
        faces = check_faces(np.asarray(faces), frames.shape[1], f"writing {target}")
    if kind == "obj":
        from ._io_obj import write_obj_frames

        if faces is None:
            raise ValueError(f"faces is required to write OBJ frames to {target}, got None")
        write_obj_frames(target, frames, faces)
    elif kind == "npz":
        atomic_write(target, lambda f: _io_npz.write_npz(f, frames, faces, fps))
    else:
        start = float(start_frame)
        atomic_write(target, lambda f: _io_cache.write_cache(f, kind, frames, fps, start=start))


def _kind(path: PathLike, *, for_write: bool = False) -> str:
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")
    text = os.fspath(path)
    p = pathlib.Path(text)
    suffix = p.suffix.lower()
    if suffix in (".npz", ".pc2", ".mdd"):
        return suffix[1:]
    if for_write:
        if suffix == "" or text.endswith(("/", os.sep)) or p.is_dir():
            return "obj"
        if suffix == ".obj":
            raise ApcaError(
                f"{text}: OBJ animations are written as a folder of frame_NNNN.obj files; give a "
                "folder"
            )
    elif suffix == ".obj" or p.is_dir() or glob.has_magic(text):
        return "obj"
    if not for_write and not p.exists():
        raise ApcaError(f"{text}: no such file or folder")
    raise ApcaError(
        f"{text}: unknown animation format {suffix or '(no suffix)'!r}; supported: {SUPPORTED}"
    )
