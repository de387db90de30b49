"""NumPy .npz archives (the layout of shared/data/anim/), read and streamed member by member.

``.npz`` (NumPy archive, the layout of shared/data/anim/): array ``vertices`` [F, V, 3] (any
real dtype; read as float32), optional ``faces`` [T, 3] (integers, 0-based), optional scalar
``fps``. Other arrays are ignored. Written uncompressed, ``vertices`` float32, ``faces`` int32,
``fps`` float64.
The ``vertices`` member is decompressed as a stream, in small reused buffers.
"""

from __future__ import annotations

import dataclasses
import io
import pathlib
import tokenize
import zipfile
import zlib
from collections.abc import Iterator

import numpy as np

from ._errors import ApcaError
from ._files import Animation, check_faces, check_frames, opening

_NPZ_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip starts with a file entry, or is empty
# Bytes per read of an .npz member: small reused buffers instead of one huge fresh one, whose
# page faults cost more than the read.
_NPZ_READ_BYTES = 1 << 20


# What zipfile raises on damaged archives; it reports an unknown compression method with
# NotImplementedError and an encrypted member with RuntimeError.
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, RuntimeError)
# What NumPy raises on a damaged .npy header (it tokenizes the header's dict literal).
_NPY_ERRORS = (*_ZIP_ERRORS, ValueError, SyntaxError, tokenize.TokenError)
# Deflate expands at most 1032:1, so a zip entry claiming more is lying (a bomb without bytes).
_DEFLATE_RATIO = 1032


def npz_open(path: pathlib.Path) -> zipfile.ZipFile:
    with opening(path) as f:
        magic = f.read(4)
    if magic not in _NPZ_MAGIC:
        raise ApcaError(
            f"{path}: not an .npz (zip) archive: magic {magic!r}, expected {_NPZ_MAGIC[0]!r}"
        )
    try:
        return zipfile.ZipFile(path)
    except _ZIP_ERRORS as err:
        raise ApcaError(f"{path}: corrupt .npz archive: {err}") from err


def _npz_small(path: pathlib.Path, zf: zipfile.ZipFile, name: str) -> np.ndarray | None:
    try:
        info = zf.getinfo(name + ".npy")
    except KeyError:
        return None
    try:
        with zf.open(info) as fp:  # the header's size must match the member's, before reading
            shape, _, dtype = _npy_header(fp)
            _check_member_size(path, info, name, shape, dtype, info.file_size - fp.tell())
        with zf.open(info) as fp:
            return np.lib.format.read_array(fp, allow_pickle=False)
    except _NPY_ERRORS as err:
        raise ApcaError(f"{path}: cannot read array {name!r}: {err}") from err


def _npy_header(fp) -> tuple[tuple[int, ...], bool, np.dtype]:
    """(shape, fortran_order, dtype) of the .npy stream `fp`, left at its first value."""
    fmt = np.lib.format
    version = fmt.read_magic(fp)
    readers = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}
    if version not in readers:
        raise ValueError(f"unsupported .npy version {version}")
    return readers[version](fp)


def _check_member_size(path, info: zipfile.ZipInfo, name: str, shape, dtype, stored: int) -> None:
    """The member's data must be exactly what its header's shape needs, and the zip entry's
    sizes must be ones the archive can hold (its compressed bytes inside the file, and able to
    expand to the uncompressed size): a lying directory is refused before any allocation."""
    method, size, packed = info.compress_type, info.file_size, info.compress_size
    if (
        info.header_offset + packed > pathlib.Path(path).stat().st_size
        or (method == zipfile.ZIP_STORED and size != packed)
        or (method == zipfile.ZIP_DEFLATED and size > _DEFLATE_RATIO * packed + (1 << 10))
    ):
        raise ApcaError(
            f"{path}: corrupt .npz archive: member {info.filename!r} claims {info.file_size} "
            f"bytes from {info.compress_size} compressed"
        )
    expected = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if stored != expected:
        problem = "truncated" if stored < expected else "trailing bytes in"
        raise ApcaError(
            f"{path}: {problem} {name!r} {list(shape)}: expected {expected} bytes, got {stored}"
        )


def npz_extras(
    path: pathlib.Path, zf: zipfile.ZipFile, n_vertices: int
) -> tuple[np.ndarray | None, float | None]:
    faces = _npz_small(path, zf, "faces")
    if faces is not None:
        faces = check_faces(faces, n_vertices, path)
    fps = _npz_small(path, zf, "fps")
    if fps is not None:
        if (
            fps.size != 1
            or fps.dtype.kind not in "iuf"
            or not (np.isfinite(fps).all() and fps.item() > 0)
        ):
            raise ApcaError(f"{path}: 'fps' must be one positive finite number, got {fps!r}")
        fps = float(fps.item())
    return faces, fps


@dataclasses.dataclass
class _NpzVertices:
    """The open 'vertices' member of an .npz, positioned at its first value."""

    fp: io.BufferedIOBase
    n_frames: int
    n_vertices: int
    dtype: np.dtype
    fortran: bool

    def blocks(self, path: pathlib.Path, chunk_frames: int) -> Iterator[tuple[int, np.ndarray]]:
        """(first frame, block) pairs; column-major data interleaves frames, so it is read whole."""
        if self.fortran:
            whole = self.read(path, 0, self.n_frames, order="F")
            for start in range(0, self.n_frames, chunk_frames):
                yield start, whole[start : start + chunk_frames]
            return
        for start in range(0, self.n_frames, chunk_frames):
            yield start, self.read(path, start, min(chunk_frames, self.n_frames - start))

    def read(self, path: pathlib.Path, start: int, count: int, order: str = "C") -> np.ndarray:
        frame_bytes = self.n_vertices * 3 * self.dtype.itemsize
        try:
            raw = self.fp.read(count * frame_bytes)
        except _ZIP_ERRORS as err:
            raise ApcaError(f"{path}: corrupt array 'vertices' near frame {start}: {err}") from err
        if len(raw) != count * frame_bytes:
            raise ApcaError(
                f"{path}: truncated 'vertices': expected {self.n_frames * frame_bytes} bytes, "
                f"got {start * frame_bytes + len(raw)}"
            )
        return np.frombuffer(raw, dtype=self.dtype).reshape(
            (count, self.n_vertices, 3), order=order
        )


def npz_vertices(path: pathlib.Path, zf: zipfile.ZipFile) -> _NpzVertices:
    """Open 'vertices' and check its .npy header against the member's stored size."""
    try:
        info = zf.getinfo("vertices.npy")
    except KeyError as err:
        names = [n.removesuffix(".npy") for n in zf.namelist()]
        raise ApcaError(
            f"{path}: no array 'vertices' (arrays: {', '.join(names) or 'none'})"
        ) from err
    try:
        fp = zf.open(info)
        shape, fortran, dtype = _npy_header(fp)
    except _NPY_ERRORS as err:
        raise ApcaError(f"{path}: cannot read array 'vertices': {err}") from err
    try:
        return _checknpz_vertices(path, info, fp, shape, fortran, dtype)
    except ApcaError:
        fp.close()
        raise


def _checknpz_vertices(path, info, fp, shape, fortran, dtype) -> _NpzVertices:
    if len(shape) != 3 or shape[2] != 3:
        raise ApcaError(f"{path}: 'vertices' must have shape [F, V, 3], got {list(shape)}")
    if dtype.kind not in "iuf" or dtype.hasobject:
        raise ApcaError(f"{path}: 'vertices' must be real numbers, got dtype {dtype}")
    n_frames, n_vertices = int(shape[0]), int(shape[1])
    _check_member_size(path, info, "vertices", shape, dtype, info.file_size - fp.tell())
    if n_frames == 0 or n_vertices == 0:
        raise ApcaError(f"{path}: empty animation: {n_frames} frames, {n_vertices} vertices")
    return _NpzVertices(fp, n_frames, n_vertices, dtype, fortran)


def iter_npz(path: pathlib.Path, chunk_frames: int) -> Iterator[np.ndarray]:
    with npz_open(path) as zf:
        member = npz_vertices(path, zf)
        with member.fp:
            for start, block in member.blocks(path, chunk_frames):
                block = block.astype(np.float32)
                check_frames(block, path, first=start)
                yield block


def read_npz(path: pathlib.Path) -> Animation:
    with npz_open(path) as zf:
        member = npz_vertices(path, zf)
        frames = np.empty((member.n_frames, member.n_vertices, 3), np.float32)
        with member.fp:
            frame_bytes = member.n_vertices * 3 * member.dtype.itemsize
            for start, block in member.blocks(path, max(1, _NPZ_READ_BYTES // frame_bytes)):
                frames[start : start + block.shape[0]] = block
        check_frames(frames, path)
        faces, fps = npz_extras(path, zf, member.n_vertices)
    return Animation(frames=frames, faces=faces, fps=fps)


def write_npz(
    f: io.BufferedIOBase, frames: np.ndarray, faces: np.ndarray | None, fps: float
) -> None:
    arrays = {"vertices": frames.astype(np.float32, copy=False), "fps": np.float64(fps)}
    if faces is not None:
        arrays["faces"] = faces.astype(np.int32, copy=False)
    np.savez(f, **arrays)


def npz_header(path: pathlib.Path) -> tuple[int, int, np.ndarray | None, float | None]:
    """(F, V, faces or None, fps or None) of an .npz, without reading its frames."""
    with npz_open(path) as zf:
        member = npz_vertices(path, zf)
        member.fp.close()
        faces, fps = npz_extras(path, zf, member.n_vertices)
    return member.n_frames, member.n_vertices, faces, fps
