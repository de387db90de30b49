"""Wavefront OBJ meshes, parsed with NumPy at the byte level: `parse_obj`.

The one OBJ reader of the project: `jaxsimp.read_points` reads ``.obj`` point files with it and
the `apca` codec its per-frame OBJ animations (as `jaxsimp.internal.parse_obj`).

Reading uses only ``v`` records (x y z; a trailing w or r g b is ignored), ``vn`` records
(x y z; more values are ignored) and ``f`` records (``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn``
corners; 1-based or negative relative indices). Texture coordinates, groups, materials and
lines are ignored; ``vn`` are per-vertex normals only when there is exactly one per ``v``
(the ``/vn`` part of a corner is not used). Vertices are kept exactly as listed (never merged
or reordered, also those that no face uses); coordinates are parsed as float64 and rounded
once to float32. Polygons with more than three corners are fan-triangulated (v0, vi, vi+1).
A malformed record raises `PointFileError` naming the file and the line.
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import re

import numpy as np
from jaxtyping import Float, Int

from .._errors import PointFileError


@dataclasses.dataclass(frozen=True)
class ObjMesh:
    """One OBJ file: `vertices` float32 [V, 3]; `normals` float32 [V, 3] or None (one ``vn``
    per ``v``, when asked for); `faces` int32 [T, 3] or None (no ``f`` records)."""

    vertices: Float[np.ndarray, "V 3"]
    normals: Float[np.ndarray, "V 3"] | None
    faces: Int[np.ndarray, "T 3"] | None


_CORNER_SUFFIX = re.compile(rb"/[^ \t\r\n]*")  # the /vt/vn part of a face corner
_IS_SPACE = np.zeros(256, bool)
_IS_SPACE[[ord(c) for c in " \t\r\n"]] = True


@dataclasses.dataclass(frozen=True)
class _Records:
    """The records of one keyword ("v", "vn" or "f") of an OBJ file.

    text: the records' lines with the keyword blanked out, newline-separated;
    counts / offsets: number of values per record and index of its first value;
    lines: 0-based line number of each record.
    """

    text: bytes
    counts: np.ndarray
    offsets: np.ndarray
    lines: np.ndarray


def _split_records(data: bytes, keys: tuple[bytes, ...] = (b"v", b"f")) -> dict[bytes, _Records]:
    """Classify lines by their first bytes and gather the records of `keys`, all vectorised.

    A record is its keyword followed by whitespace or the line end ("v", not "vn" or "vt").
    """
    buf = np.frombuffer(data + b"\n", np.uint8).copy()
    ends = np.flatnonzero(buf == 10)
    starts = np.concatenate([[0], ends[:-1] + 1])

    def byte_at(k: int) -> np.ndarray:  # byte k of every line (a line end stops every match)
        return buf[np.minimum(starts + k, buf.size - 1)]

    kinds = {}
    for key in keys:
        match = _IS_SPACE[byte_at(len(key))]
        for k, byte in enumerate(key):
            match &= byte_at(k) == byte
        kinds[key] = np.flatnonzero(match)
    for key, lines in kinds.items():
        for k in range(len(key)):
            buf[starts[lines] + k] = 32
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


def _read_bytes(path: pathlib.Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except FileNotFoundError as err:
        raise PointFileError(f"{path}: no such file") from err
    except OSError as err:
        raise PointFileError(f"{path}: cannot read: {err.strerror or err}") from err


def parse_obj(path: str | os.PathLike, *, normals: bool = True) -> ObjMesh:
    """Vertices, normals and triangles of one OBJ file (see the module docstring for what is
    read). normals=False skips the ``vn`` records (`ObjMesh.normals` is then None).

    Vectorised: NumPy classifies the lines, counts the values per record and converts them
    all at once (about 35 ms for 8k vertices and 17k faces on a loaded 2-core machine, where
    trimesh.load(process=False) took 43 ms). Raises `PointFileError` naming file and line.
    """
    path = pathlib.Path(path)
    data = _read_bytes(path)
    if b"#" in data:
        data = re.sub(rb"#[^\n]*", b"", data)
    if data[:1] in (b" ", b"\t") or b"\n " in data or b"\n\t" in data:
        data = re.sub(rb"(?m)^[ \t]+", b"", data)
    records = _split_records(data, (b"v", b"vn", b"f") if normals else (b"v", b"f"))
    vertices = _parse_vertices(path, data, records[b"v"])
    faces = _parse_faces(path, data, records[b"f"], records[b"v"].lines, vertices.shape[0])
    vn = None
    if normals and records[b"vn"].lines.size:
        vn = _parse_vertices(path, data, records[b"vn"], what="normal")
        if vn.shape[0] != vertices.shape[0]:
            vn = None
    return ObjMesh(vertices, vn, faces)


def _line(data: bytes, line: int | np.integer) -> str:
    """'line N: <text>' for error messages (line is 0-based)."""
    text = data.split(b"\n")[line].strip().decode(errors="replace")
    return f"line {line + 1}: {text!r}"


def _parse_vertices(
    path: pathlib.Path, data: bytes, v: _Records, what: str = "vertex"
) -> np.ndarray:
    short = np.flatnonzero(v.counts < 3)
    if short.size:
        raise PointFileError(f"{path} {_line(data, v.lines[short[0]])}: a {what} needs x y z")
    tokens = v.text.split()
    try:
        if (v.counts == 3).all():
            return np.array(tokens, dtype=np.float64).reshape(-1, 3).astype(np.float32)
        picked = np.array(tokens, dtype=np.bytes_)[v.offsets[:, None] + np.arange(3)]
        return picked.astype(np.float64).astype(np.float32)
    except ValueError as err:
        k = next((k for k, o in enumerate(v.offsets) if not _all_floats(tokens[o : o + 3])), 0)
        raise PointFileError(f"{path} {_line(data, v.lines[k])}: cannot parse the {what}") from err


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
        raise PointFileError(
            f"{path} {_line(data, f.lines[short[0]])}: a face needs 3 or more corners"
        )
    tokens = _CORNER_SUFFIX.sub(b"", f.text).split()
    try:
        values = np.array(tokens, dtype=np.int64)
    except (ValueError, OverflowError) as err:
        k = next(
            (k for k, t in enumerate(tokens) if not t.lstrip(b"+-").isdigit() or len(t) > 18), 0
        )
        record = int(np.searchsorted(f.offsets, k, side="right")) - 1
        raise PointFileError(
            f"{path} {_line(data, f.lines[record])}: cannot parse the face"
        ) from err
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
        raise PointFileError(
            f"{path} {_line(data, f.lines[source[bad[0]]])}: face indexes outside the {n_vertices} "
            "vertices (OBJ indices run 1..V, or -1..-V counting back)"
        )
    return index.astype(np.int32)
