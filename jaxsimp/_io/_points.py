"""Point-cloud files: PLY, OBJ, XYZ and NPZ, read and written.

- PLY (ASCII or binary, read with trimesh; written as binary little-endian with float32
  x y z (float64 for float64 mesh vertices) and, when given, nx ny nz, plus an optional
  int32 triangle list).
- OBJ: `v` / `vn` / `f` lines (read with `_obj.parse_obj`, not with trimesh, which drops
  vertices that no face uses: those are points too). Polygons are fanned into triangles; `vn`
  are taken as per-point normals when there is one per `v`.
- XYZ: whitespace-separated text, one point a line: x y z [nx ny nz]; `#` comments.
- NPZ: `points` float [N, 3], optional `normals` [N, 3] and `faces` int [T, 3] (no pickles).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
import tokenize
import zipfile
import zlib

import numpy as np
from jaxtyping import Float, Int

from .._errors import PointFileError
from .._types import Points
from ._files import atomic_path
from ._obj import parse_obj

FORMATS = (".ply", ".obj", ".xyz", ".npz")
# What np.load raises on a damaged archive or .npy header, besides ValueError and OSError.
_READ_ERRORS = (
    zipfile.BadZipFile,
    zlib.error,
    EOFError,
    NotImplementedError,
    SyntaxError,
    tokenize.TokenError,
)
_PLY_HEADER_MAX = 1 << 16  # bytes searched for end_header
_PLY_SIZES = {
    t: n
    for n, names in (
        (1, ("char", "uchar", "int8", "uint8")),
        (2, ("short", "ushort", "int16", "uint16")),
        (4, ("int", "uint", "int32", "uint32", "float", "float32")),
        (8, ("double", "float64")),
    )
    for t in names
}


@dataclasses.dataclass(frozen=True)
class PointData:
    """Contents of a point file: `points` float32 [N, 3], `normals` float32 [N, 3] or None,
    `faces` int32 [T, 3] or None (a mesh file's triangles: the reference surface)."""

    points: Float[np.ndarray, "N 3"]
    normals: Float[np.ndarray, "N 3"] | None
    faces: Int[np.ndarray, "T 3"] | None


def _suffix(path: pathlib.Path) -> str:
    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise ValueError(
            f"unsupported point file extension {path.suffix!r} of {path}; use one of {FORMATS}"
        )
    return ext


def _from_trimesh(obj: object, path: pathlib.Path) -> PointData:
    import trimesh

    if isinstance(obj, trimesh.Scene):
        geoms = list(obj.geometry.values())
        if len(geoms) != 1:
            raise PointFileError(f"{path}: holds {len(geoms)} geometries; expected one")
        obj = geoms[0]
    vertices = np.asarray(getattr(obj, "vertices", np.zeros((0, 3))), dtype=np.float32)
    faces = getattr(obj, "faces", None)
    faces = None if faces is None or len(faces) == 0 else np.asarray(faces, dtype=np.int32)
    normals = None
    ply = getattr(obj, "metadata", {}).get("_ply_raw", {}).get("vertex", {}).get("data")
    # Binary PLY: a structured array; ASCII: a dict of columns.
    names = () if ply is None else ply.dtype.names if hasattr(ply, "dtype") else tuple(ply)
    if all(c in names for c in ("nx", "ny", "nz")):
        columns = [np.asarray(ply[c]).reshape(-1) for c in ("nx", "ny", "nz")]
        normals = np.stack(columns, axis=1).astype(np.float32)
    return PointData(vertices, normals, faces)


def read_points(path: str | os.PathLike) -> PointData:
    """Read a PLY, OBJ, XYZ or NPZ file (by extension). Raises PointFileError on bad files."""
    path = pathlib.Path(path)
    ext = _suffix(path)
    if not path.is_file():
        raise PointFileError(f"{path}: no such file")
    try:
        if ext == ".npz":
            with np.load(path, allow_pickle=False) as z:
                if "points" not in z:
                    raise PointFileError(f"{path}: no 'points' array (has {sorted(z.files)})")
                arrays = [
                    np.asarray(z[name], dtype=dtype) if name in z else None
                    for name, dtype in (("points", np.float32), ("normals", np.float32))
                ] + [np.asarray(z["faces"], dtype=np.int32) if "faces" in z else None]
            for name, array in zip(("points", "normals", "faces"), arrays):
                if array is not None and (array.ndim != 2 or array.shape[1] != 3):
                    raise PointFileError(
                        f"{path}: {name} have shape {array.shape}; expected [N, 3]"
                    )
            if arrays[1] is not None and arrays[1].shape != arrays[0].shape:
                raise PointFileError(
                    f"{path}: normals have shape {arrays[1].shape}; points {arrays[0].shape}"
                )
            data = PointData(*arrays)
        elif ext == ".xyz":
            table = np.loadtxt(path, dtype=np.float64, comments="#", ndmin=2)
            if table.shape[1] not in (3, 6):
                raise PointFileError(
                    f"{path}: {table.shape[1]} columns; expected 3 (x y z) or 6 (x y z nx ny nz)"
                )
            data = PointData(
                table[:, :3].astype(np.float32),
                table[:, 3:].astype(np.float32) if table.shape[1] == 6 else None,
                None,
            )
        elif ext == ".obj":
            mesh = parse_obj(path)
            data = PointData(mesh.vertices, mesh.normals, mesh.faces)
        else:
            _check_ply(path)
            import trimesh  # PLY (and what else trimesh reads); 1-2 s to import

            try:
                loaded = trimesh.load(path, process=False, force=None)
            except (TypeError, NameError) as exc:  # trimesh's parser on malformed element data
                raise PointFileError(f"{path}: not a valid PLY file: {exc}") from exc
            data = _from_trimesh(loaded, path)
    except MemoryError as exc:
        raise PointFileError(f"{path}: its arrays claim more memory than there is") from exc
    except (*_READ_ERRORS, ValueError, KeyError, IndexError, OSError) as exc:
        if isinstance(exc, PointFileError):
            raise
        what = "not a valid PLY file" if ext == ".ply" else f"cannot read as {ext[1:].upper()}"
        raise PointFileError(f"{path}: {what}: {exc}") from exc
    p = data.points
    if p.ndim != 2 or p.shape[1] != 3:
        raise PointFileError(f"{path}: points have shape {p.shape}; expected [N, 3]")
    if data.normals is not None and data.normals.shape != p.shape:
        raise PointFileError(
            f"{path}: normals shape {data.normals.shape} differs from points shape {p.shape}"
        )
    if data.faces is not None and (data.faces.ndim != 2 or data.faces.shape[1] != 3):
        raise PointFileError(f"{path}: faces have shape {data.faces.shape}; expected [T, 3]")
    if (
        data.faces is not None
        and data.faces.size
        and not (0 <= data.faces.min() and data.faces.max() < len(p))
    ):
        raise PointFileError(
            f"{path}: face indices span [{data.faces.min()}, {data.faces.max()}], outside the "
            f"{len(p)} points"
        )
    bad = ~np.isfinite(p).all(axis=1)
    if bad.any():
        i, count = int(np.argmax(bad)), int(bad.sum())
        what = "1 point is" if count == 1 else f"{count} points are"
        coords = " ".join(f"{float(v):g}" for v in p[i])
        raise PointFileError(
            f"{path}: {what} not finite ({'' if count == 1 else 'first: '}point {i}: {coords})"
        )
    return data


def _check_ply(path: pathlib.Path) -> None:
    """PointFileError for a PLY file whose header is malformed or promises more data than the
    file holds (what trimesh would fail on with an unrelated IndexError or read short)."""

    def invalid(reason: str) -> PointFileError:
        return PointFileError(f"{path}: not a valid PLY file: {reason}")

    with open(path, "rb") as fh:
        head = fh.read(_PLY_HEADER_MAX)
    if head[:4] not in (b"ply\n", b"ply\r"):
        raise invalid(f"it does not start with the line 'ply' (starts with {head[:8]!r})")
    end = head.find(b"end_header")
    body = head.find(b"\n", end) + 1 if end >= 0 else 0
    if body == 0:
        raise invalid(f"no end_header line in its first {_PLY_HEADER_MAX} bytes")
    try:
        lines = head[:end].decode("ascii").splitlines()[1:]
    except UnicodeDecodeError:
        raise invalid("its header is not ASCII text") from None
    fmt, elements = None, []  # (name, count, minimum bytes per row)
    for number, line in enumerate(lines, start=2):
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) == 3:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append([words[1], int(words[2]), 0])
        elif words[0] == "property" and elements and len(words) == 3 and words[1] in _PLY_SIZES:
            elements[-1][2] += _PLY_SIZES[words[1]]
        elif (
            words[0] == "property"
            and elements
            and len(words) == 5
            and words[1] == "list"
            and words[2] in _PLY_SIZES
            and words[3] in _PLY_SIZES
        ):
            elements[-1][2] += _PLY_SIZES[words[2]]  # at least the count
        else:
            raise invalid(f"header line {number} {line.strip()!r} is not a PLY header line")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise invalid(f"format {fmt!r} (expected ascii, binary_little_endian or binary_big_endian)")
    promised = ", ".join(f"{count} {name}" for name, count, _ in elements) or "no elements"
    if fmt == "ascii":
        need, rows = sum(count for _, count, _ in elements), 0
        with open(path, "rb") as fh:
            fh.seek(body)
            for row in fh:
                rows += bool(row.strip())
                if rows >= need:
                    break
        if rows < need:
            raise invalid(f"its header promises {promised} ({need} rows), but {rows} rows follow")
    else:
        need = sum(count * size for _, count, size in elements)
        have = path.stat().st_size - body
        if have < need:
            raise invalid(
                f"its header promises {promised} (at least {need} bytes), but {have} bytes follow"
            )


def write_obj(
    path: pathlib.Path, p: np.ndarray, n: np.ndarray | None, f: np.ndarray | None
) -> None:
    """`v`, `vn` and 1-based `f` lines; 9 significant digits read float32 back exactly, 17
    float64."""
    g = ".17g" if p.dtype == np.float64 else ".9g"
    with open(path, "w") as fh:
        fh.write("".join(f"v {a:{g}} {b:{g}} {c:{g}}\n" for a, b, c in p))
        if n is not None:
            fh.write("".join(f"vn {a:{g}} {b:{g}} {c:{g}}\n" for a, b, c in n))
        if f is not None:
            fh.write("".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))


def write_ply(
    path: pathlib.Path, p: np.ndarray, n: np.ndarray | None, f: np.ndarray | None
) -> None:
    names = ["x", "y", "z"] + (["nx", "ny", "nz"] if n is not None else [])
    double = p.dtype == np.float64
    vertex = np.empty(p.shape[0], dtype=[(c, "<f8" if double else "<f4") for c in names])
    for i, c in enumerate("xyz"):
        vertex[c] = p[:, i]
        if n is not None:
            vertex["n" + c] = n[:, i]
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {p.shape[0]}"]
    header += [f"property {'double' if double else 'float'} {c}" for c in names]
    if f is not None:
        header += [f"element face {f.shape[0]}", "property list uchar int vertex_indices"]
    header.append("end_header")
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        fh.write(vertex.tobytes())
        if f is not None:
            face = np.empty(f.shape[0], dtype=[("n", "u1"), ("v", "<i4", (3,))])
            face["n"], face["v"] = 3, f
            fh.write(face.tobytes())


def write_points(
    path: str | os.PathLike,
    points: Points,
    *,
    normals: Float[np.ndarray, "N 3"] | None = None,
    faces: Int[np.ndarray, "T 3"] | None = None,
) -> None:
    """Write points (optionally normals, faces) as PLY, OBJ, XYZ or NPZ (by extension).

    XYZ cannot hold faces (ValueError if given). The file is written to a temporary name in
    the same folder and renamed, so a failed write leaves no partial file.
    """
    path = pathlib.Path(path)
    ext = _suffix(path)
    p = np.asarray(points, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must have shape [N, 3], got {p.shape}")
    n = None if normals is None else np.asarray(normals, dtype=np.float32)
    if n is not None and n.shape != p.shape:
        raise ValueError(f"normals shape {n.shape} differs from points shape {p.shape}")
    f = None if faces is None else np.asarray(faces, dtype=np.int32)
    if f is not None and ext == ".xyz":
        raise ValueError("XYZ files cannot hold faces; use PLY, OBJ or NPZ")
    with atomic_path(path, suffix=ext) as tmp:
        if ext == ".ply":
            write_ply(tmp, p, n, f)
        elif ext == ".npz":
            arrays = (
                {"points": p}
                | ({"normals": n} if n is not None else {})
                | ({"faces": f} if f is not None else {})
            )
            np.savez(tmp, **arrays)
        elif ext == ".xyz":
            np.savetxt(tmp, p if n is None else np.concatenate([p, n], axis=1), fmt="%.9g")
        else:
            write_obj(tmp, p, n, f)
