"""Per-frame Wavefront OBJ animations: a folder, a glob pattern or one file of .obj meshes.

Reading uses only ``v`` records (x y z; a trailing w or r g b is ignored) and ``f`` records
(``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn`` corners; 1-based or negative relative indices).
Normals, texture coordinates, groups, materials and lines are ignored. Vertices are kept
exactly as listed (never merged or reordered); coordinates are parsed as float64 and rounded
once to float32. Polygons with more than three corners are fan-triangulated (v0, vi, vi+1).

Frames are the .obj files of the folder or pattern, ordered by the last number in the file
name (2.obj before 10.obj; 0001.obj ...). Every frame must have the vertex count and the faces
of the first one.

Writing makes a folder of frame_0001.obj, frame_0002.obj, ... (4 digits, more past 9999
frames), coordinates as '%.9g' (9 significant digits: every float32 reads back identical),
1-based triangles. The folder is written beside the target under a temporary name and renamed
into place, so a failed write leaves nothing behind. An existing target folder is replaced only
when it is empty (one atomic rename) or holds nothing but frame_*.obj files (renamed aside,
the new one renamed in, the old one deleted; a failure in between renames the old one back),
so no other file of the user's is ever deleted.
"""

from __future__ import annotations

import dataclasses
import glob
import os
import pathlib
import re
import shutil
from collections.abc import Iterator

import numpy as np

from jaxsimp.internal import temporary_sibling

from ._errors import ApcaError
from ._files import Animation, PathLike, check_frames, opening

_OUR_FILES = re.compile(r"frame_\d+\.obj")


@dataclasses.dataclass(frozen=True)
class _Mesh:
    vertices: np.ndarray  # float32 [V, 3]
    faces: np.ndarray | None  # int32 [T, 3]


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


_CORNER_SUFFIX = re.compile(rb"/[^ \t\r\n]*")  # the /vt/vn part of a face corner
_IS_SPACE = np.zeros(256, bool)
_IS_SPACE[[ord(c) for c in " \t\r\n"]] = True


@dataclasses.dataclass(frozen=True)
class _Records:
    """The "v" or "f" records of an OBJ file.

    text: the records' lines with the keyword blanked out, newline-separated;
    counts / offsets: number of values per record and index of its first value;
    lines: 0-based line number of each record.
    """

    text: bytes
    counts: np.ndarray
    offsets: np.ndarray
    lines: np.ndarray


def _split_records(data: bytes) -> dict[bytes, _Records]:
    """Classify lines by their first byte and gather v and f records, all vectorised.

    A record is its keyword followed by whitespace or the line end ("v", not "vn" or "vt").
    """
    buf = np.frombuffer(data + b"\n", np.uint8).copy()
    ends = np.flatnonzero(buf == 10)
    starts = np.concatenate([[0], ends[:-1] + 1])
    plain_keyword = _IS_SPACE[buf[np.minimum(starts + 1, buf.size - 1)]]
    kinds = {key: np.flatnonzero((buf[starts] == ord(key)) & plain_keyword) for key in (b"v", b"f")}
    for lines in kinds.values():
        buf[starts[lines]] = 32
    records = {}
    for key, lines in kinds.items():
        lengths = ends[lines] - starts[lines] + 1
        is_record = np.zeros(starts.size, bool)
        is_record[lines] = True
        text = buf[np.repeat(is_record, ends - starts + 1)]
        gap = _IS_SPACE[text]
        first = ~gap
        first[1:] &= gap[:-1]
        record_starts = np.cumsum(lengths) - lengths
        tokens_before = np.searchsorted(np.flatnonzero(first), np.append(record_starts, text.size))
        counts = np.diff(tokens_before)
        records[key] = _Records(text.tobytes(), counts, tokens_before[:-1], lines)
    return records


def parse_obj(path: pathlib.Path) -> _Mesh:
    """Vertices and triangles of one OBJ file (see the module docstring for what is read).

    Vectorised: NumPy classifies the lines, counts the values per record and converts them
    all at once (about 35 ms for 8k vertices and 17k faces on a loaded 2-core machine, where
    trimesh.load(process=False) took 43 ms).
    """
    with opening(path) as f:
        data = f.read()
    if b"#" in data:
        data = re.sub(rb"#[^\n]*", b"", data)
    if data[:1] in (b" ", b"\t") or b"\n " in data or b"\n\t" in data:
        data = re.sub(rb"(?m)^[ \t]+", b"", data)
    records = _split_records(data)
    vertices = _parse_vertices(path, data, records[b"v"])
    faces = _parse_faces(path, data, records[b"f"], records[b"v"].lines, vertices.shape[0])
    return _Mesh(vertices, faces)


def _line(data: bytes, line: int) -> str:
    """'line N: <text>' for error messages (line is 0-based)."""
    text = data.split(b"\n")[line].strip().decode(errors="replace")
    return f"line {line + 1}: {text!r}"


def _parse_vertices(path: pathlib.Path, data: bytes, v: _Records) -> np.ndarray:
    short = np.flatnonzero(v.counts < 3)
    if short.size:
        raise ApcaError(f"{path} {_line(data, v.lines[short[0]])}: a vertex needs x y z")
    tokens = v.text.split()
    try:
        if (v.counts == 3).all():
            return np.array(tokens, dtype=np.float64).reshape(-1, 3).astype(np.float32)
        picked = np.array(tokens, dtype=np.bytes_)[v.offsets[:, None] + np.arange(3)]
        return picked.astype(np.float64).astype(np.float32)
    except ValueError as err:
        k = next((k for k, o in enumerate(v.offsets) if not _all_floats(tokens[o : o + 3])), 0)
        raise ApcaError(f"{path} {_line(data, v.lines[k])}: cannot parse the vertex") from err


def _all_floats(tokens: list[bytes]) -> bool:
    try:
        [float(t) for t in tokens]
    except ValueError:
        return False
    return True


def _parse_faces(
    path: pathlib.Path, data: bytes, f: _Records, v_lines: np.ndarray, n_vertices: int
):
    if f.lines.size == 0:
        return None
    short = np.flatnonzero(f.counts < 3)
    if short.size:
        raise ApcaError(f"{path} {_line(data, f.lines[short[0]])}: a face needs 3 or more corners")
    tokens = _CORNER_SUFFIX.sub(b"", f.text).split()
    try:
        values = np.array(tokens, dtype=np.int64)
    except (ValueError, OverflowError) as err:
        k = next(
            (k for k, t in enumerate(tokens) if not t.lstrip(b"+-").isdigit() or len(t) > 18), 0
        )
        record = int(np.searchsorted(f.offsets, k, side="right")) - 1
        raise ApcaError(f"{path} {_line(data, f.lines[record])}: cannot parse the face") from err
    # Fan triangulation: record r with n corners gives (c0, cj, cj+1) for j = 1 .. n-2.
    per_record = f.counts - 2
    source = np.repeat(np.arange(f.counts.size), per_record)
    j = np.arange(source.size) - np.repeat(np.cumsum(per_record) - per_record, per_record) + 1
    first = f.offsets[source]
    raw = np.stack([values[first], values[first + j], values[first + j + 1]], axis=1)
    # A negative index counts back from the vertices listed so far.
    listed_before = np.searchsorted(v_lines, f.lines)[source][:, None]
    index = np.where(raw > 0, raw - 1, listed_before + raw)
    bad = np.flatnonzero(((raw == 0) | (index < 0) | (index >= n_vertices)).any(axis=1))
    if bad.size:
        raise ApcaError(
            f"{path} {_line(data, f.lines[source[bad[0]]])}: face indexes outside the {n_vertices} "
            "vertices (OBJ indices run 1..V, or -1..-V counting back)"
        )
    return index.astype(np.int32)


def _frames(files: list[pathlib.Path]) -> Iterator[tuple[int, pathlib.Path, _Mesh]]:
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
