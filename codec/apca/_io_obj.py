"""Per-frame Wavefront OBJ animations: a folder, a glob pattern or one file of .obj meshes.

Each frame is read with jaxsimp's one OBJ parser, `jaxsimp.internal.parse_obj` (its module
docstring says what is read: ``v`` and ``f`` records, polygons fanned, vertices kept exactly
as listed and rounded once to float32); ``vn`` normals are not read here.

Frames are the .obj files of the folder or pattern, ordered by the last number in the file
name (2.obj before 10.obj; 0001.obj ...). Every frame must have the vertex count and the faces
of the first one.

Writing makes a folder of frame_0001.obj, frame_0002.obj, ... (4 digits, more past 9999
frames), coordinates as '%.9g' (9 significant digits: every float32 reads back identical),
1-based triangles. The folder is written beside the target under a temporary name and renamed
into place, so a failed write leaves nothing behind. An existing target folder is replaced only
when it is empty (one atomic rename) or holds nothing but frame_*.obj files (renamed aside,
the new one renamed in, the old one deleted; a failure in between renames the old one back),
so no other file of the user's is ever deleted. Temporary folders that a killed writer left
beside the target (`.TARGET.<pid>-<hex>.tmp`, the pid gone) are removed by the next write.
"""

from __future__ import annotations

import glob
import os
import pathlib
import re
import shutil
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from jaxsimp.internal import remove_stale_temporaries, temporary_sibling

from ._errors import ApcaError
from ._files import Animation, PathLike, check_frames

if TYPE_CHECKING:
    from jaxsimp.internal import ObjMesh

_OUR_FILES = re.compile(r"frame_\d+\.obj")


def frame_files(path: PathLike) -> list[pathlib.Path]:
    """The .obj files of a folder, glob pattern or single file, in numeric frame order."""
    text = os.fspath(path)
    p = pathlib.Path(text)
    if p.is_dir():
        files = [c for c in p.iterdir() if c.suffix.lower() == ".obj" and c.is_file()]
        where = "in folder"
    elif glob.has_magic(text):
        files = [
            pathlib.Path(m)
            for m in glob.glob(text)
            if m.lower().endswith(".obj") and os.path.isfile(m)
        ]
        where = "match the pattern"
    elif p.is_file():
        return [p]
    else:
        raise ApcaError(f"{text}: no such file or folder")
    if not files:
        raise ApcaError(f"{text}: no .obj files {where}")
    if len(files) == 1:
        return files
    numbered = []
    for f in files:
        digits = re.findall(r"\d+", f.stem)
        if not digits:
            raise ApcaError(
                f"{f}: no frame number in the file name (frames are ordered by it, e.g. 0001.obj)"
            )
        numbered.append((int(digits[-1]), f.name, f))
    numbered.sort()
    for (n, _, a), (m, _, b) in zip(numbered, numbered[1:]):
        if n == m:
            raise ApcaError(f"{b}: same frame number {n} as {a.name}")
    return [f for _, _, f in numbered]


def parse_obj(path: pathlib.Path) -> ObjMesh:
    """Vertices and triangles of one OBJ file (`jaxsimp.internal.parse_obj`, ``vn`` skipped);
    its `jaxsimp.PointFileError` becomes an `ApcaError` with the same message."""
    from jaxsimp import PointFileError
    from jaxsimp.internal import parse_obj as parse

    try:
        return parse(path, normals=False)
    except PointFileError as err:
        raise ApcaError(str(err)) from err


def _frames(files: list[pathlib.Path]) -> Iterator[tuple[int, pathlib.Path, ObjMesh]]:
    """Parse each frame and check it against the first: same vertex count, same faces."""
    first = None
    for t, file in enumerate(files):
        mesh = parse_obj(file)
        check_frames(mesh.vertices[None], file, first=t)
        if first is None:
            first = mesh
        elif mesh.vertices.shape[0] != first.vertices.shape[0]:
            raise ApcaError(
                f"{file}: {mesh.vertices.shape[0]} vertices, but {files[0].name} has "
                f"{first.vertices.shape[0]} "
                "(every frame needs the same vertices)"
            )
        elif not _same_faces(mesh.faces, first.faces):
            raise ApcaError(
                f"{file}: faces differ from {files[0].name} "
                f"({_face_difference(mesh.faces, first.faces)})"
            )
        yield t, file, mesh


def _same_faces(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))


def _face_difference(a: np.ndarray | None, b: np.ndarray | None) -> str:
    if a is None or b is None or a.shape != b.shape:
        return f"{0 if a is None else a.shape[0]} faces against {0 if b is None else b.shape[0]}"
    k = int(np.flatnonzero((a != b).any(axis=1))[0])
    return f"first at face {k}: {(a[k] + 1).tolist()} against {(b[k] + 1).tolist()}, 1-based"


def read_obj_frames(path: PathLike) -> Animation:
    files = frame_files(path)
    frames = None
    for t, _, mesh in _frames(files):
        if frames is None:
            frames = np.empty((len(files), *mesh.vertices.shape), np.float32)
            faces = mesh.faces
        frames[t] = mesh.vertices
    return Animation(frames=frames, faces=faces, fps=None)


def iter_obj_chunks(path: PathLike, chunk_frames: int) -> Iterator[np.ndarray]:
    files = frame_files(path)
    block = []
    for _, _, mesh in _frames(files):
        block.append(mesh.vertices)
        if len(block) == chunk_frames:
            yield np.stack(block)
            block = []
    if block:
        yield np.stack(block)


def write_obj_frames(target: pathlib.Path, frames: np.ndarray, faces: np.ndarray) -> None:
    """Write frame_NNNN.obj files into a fresh folder, then rename it onto target."""
    replace_old = _check_replaceable(target)
    remove_stale_temporaries(target)
    tmp = temporary_sibling(target)
    try:
        os.mkdir(tmp)
    except OSError as err:
        raise ApcaError(f"{target}: cannot write: {err.strerror or err}") from err
    done = False
    try:
        n_frames, n_vertices = frames.shape[:2]
        width = max(4, len(str(n_frames)))
        face_text = (
            ("f %d %d %d\n" * faces.shape[0]) % tuple((faces.astype(np.int64) + 1).ravel().tolist())
        ).encode()
        vertex_format = "v %.9g %.9g %.9g\n" * n_vertices
        for t in range(n_frames):
            values = tuple(frames[t].astype(np.float32).ravel().tolist())
            with open(tmp / f"frame_{t + 1:0{width}d}.obj", "wb") as f:
                f.write((vertex_format % values).encode())
                f.write(face_text)
        _swap_into_place(tmp, target, replace_old)
        done = True
    except OSError as err:
        raise ApcaError(f"{target}: cannot write: {err.strerror or err}") from err
    finally:
        if not done:
            shutil.rmtree(tmp, ignore_errors=True)


def _check_replaceable(target: pathlib.Path) -> bool:
    """True when target is a folder of our frame files to replace; raise if it holds others."""
    if not target.exists():
        return False
    if not target.is_dir():
        raise ApcaError(f"{target}: exists and is not a folder")
    foreign = sorted(c.name for c in target.iterdir() if not _OUR_FILES.fullmatch(c.name))
    if foreign:
        raise ApcaError(
            f"{target}: refusing to replace a folder that holds other files (e.g. {foreign[0]})"
        )
    return any(target.iterdir())


def _swap_into_place(tmp: pathlib.Path, target: pathlib.Path, replace_old: bool) -> None:
    if not replace_old:
        os.replace(tmp, target)  # an empty folder is replaced atomically
        return
    old = temporary_sibling(target)
    os.rename(target, old)
    try:
        os.rename(tmp, target)
    except OSError:
        os.rename(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)
