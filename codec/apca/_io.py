"""Readers and writers of animated meshes: .npz, per-frame OBJ folders, PC2 and MDD caches.

An animation is X[F, V, 3] float32 (frame, vertex, xyz) plus optional triangles [T, 3]
(0-based int32, shared by every frame) and a frame rate. Vertices are never merged,
reordered or rescaled by any reader or writer. What each format stores (all checked against
the Blender add-ons io_export_pc2.py and io_shape_mdd, which read and write these layouts):

``.npz`` (NumPy archive, the layout of shared/data/anim/): array ``vertices`` [F, V, 3] (any
real dtype; read as float32), optional ``faces`` [T, 3] (integers, 0-based), optional scalar
``fps``. Other arrays are ignored. Written uncompressed, ``vertices`` float32, ``faces`` int32,
``fps`` float64.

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
as frames and ignores startFrame / sampleRate. The writer stores startFrame 0.0 and
sampleRate 1.0 (sample i is frame i).

MDD (LightWave Motion Designer), big-endian, no magic::

    offset  type                        field
    0       int32                       numFrames (F)
    4       int32                       numPoints (V)
    8       float32[F]                  time of each frame in seconds
    8+4F    float32[F][V][3]            positions

The writer stores times i / fps (i = 0 ... F-1), as Blender does. The reader derives fps from
evenly spaced times: 1 / step, snapped to 3 decimals when that lies within float32 rounding
(24, 25, 29.97 come back exactly); None for a single frame or uneven times. Blender's optional
"rest frame" is an ordinary first frame in the file and is read as one.

OBJ: a folder, a glob pattern or one file of per-frame Wavefront OBJ meshes; see _io_obj.py.

Large inputs: PC2 and MDD are read with np.fromfile and streamed with np.memmap;
``iter_animation_chunks`` yields bounded blocks of frames for every format (the .npz member is
decompressed as a stream), so inputs larger than memory can be processed.

Writes are atomic: a temporary file (or folder, for OBJ) beside the target, then os.replace;
a failed write leaves neither a partial file nor the temporary one.
"""

from __future__ import annotations

import dataclasses
import glob
import io
import os
import pathlib
import secrets
import struct
import zipfile
import zlib
from collections.abc import Callable, Iterator

import numpy as np
from jaxtyping import Float, Int

from jaxsimp._types import Faces, Frames

from ._errors import ApcaError

PathLike = str | os.PathLike

PC2_MAGIC = b"POINTCACHE2\0"
PC2_VERSION = 1
PC2_HEADER = struct.Struct("<12siiffi")
MDD_HEADER = struct.Struct(">ii")
SUPPORTED = (
    ".npz, .pc2, .mdd, .obj, a folder of .obj files, or a glob pattern such as 'frames/*.obj'"
)
_NPZ_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a zip starts with a file entry, or is empty
_WRITE_BLOCK_FLOATS = 1 << 22  # 16 MiB per write: bounded extra memory for the byte-swapped copy
# Bytes per read of an .npz member: small reused buffers instead of one huge fresh one, whose
# page faults cost more than the read (measured: 4.8 MB in 1 MiB reads 2 ms, in one read 20 ms).
_NPZ_READ_BYTES = 1 << 20


@dataclasses.dataclass(frozen=True, eq=False)
class Animation:
    """An animated mesh with fixed connectivity.

    Attributes:
        frames: float32 [F, V, 3], vertex positions per frame (F >= 1, V >= 1, all finite).
        faces: int32 [T, 3] 0-based triangles shared by every frame, or None (point caches).
        fps: frames per second, e.g. 24.0, or None where the format does not store a rate.
    """

    frames: Float[np.ndarray, "F V 3"]
    faces: Int[np.ndarray, "T 3"] | None = None
    fps: float | None = None

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.frames.shape[1])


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
    fps = _check_fps(fps, allow_none=True)
    kind = _kind(path)
    if kind == "obj":
        from ._io_obj import read_obj_frames  # _io_obj builds on this module's helpers

        anim = read_obj_frames(path)
    elif kind == "npz":
        anim = _read_npz(pathlib.Path(path))
    else:
        anim = _read_cache(pathlib.Path(path), kind)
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
        yield from _iter_npz(pathlib.Path(path), chunk_frames)
    else:
        source = pathlib.Path(path)
        n_frames, n_vertices, offset, dtype, _ = _cache_layout(source, kind)
        data = np.memmap(
            source, dtype=dtype, mode="r", offset=offset, shape=(n_frames, n_vertices, 3)
        )
        for start in range(0, n_frames, chunk_frames):
            block = np.asarray(data[start : start + chunk_frames], dtype=np.float32)
            check_frames(block, source, first=start)
            yield block


@dataclasses.dataclass(frozen=True, eq=False)
class AnimationHeader:
    """What an animation file says about itself, read without its frames.

    Attributes:
        n_frames: F >= 1; n_vertices: V >= 1.
        faces: int32 [T, 3] 0-based triangles, or None; fps: frames per second, or None.
    """

    n_frames: int
    n_vertices: int
    faces: Int[np.ndarray, "T 3"] | None = None
    fps: float | None = None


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
        with _npz_open(source) as zf:
            member = _npz_vertices(source, zf)
            member.fp.close()
            faces, fps = _npz_extras(source, zf, member.n_vertices)
        return AnimationHeader(member.n_frames, member.n_vertices, faces, fps)
    n_frames, n_vertices, _, _, fps = _cache_layout(source, kind)
    return AnimationHeader(n_frames, n_vertices, None, fps)


def write_animation(
    path: PathLike,
    frames: Frames,
    *,
    faces: Faces | None = None,
    fps: float | int = 24.0,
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
    """
    fps = _check_fps(fps, allow_none=False)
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
        atomic_write(target, lambda f: _write_npz(f, frames, faces, fps))
    elif kind == "pc2":
        header = PC2_HEADER.pack(PC2_MAGIC, PC2_VERSION, frames.shape[1], 0.0, 1.0, frames.shape[0])
        atomic_write(target, lambda f: _write_blocks(f, header, frames, "<f4"))
    else:
        times = (np.arange(frames.shape[0], dtype=np.float64) / fps).astype(">f4").tobytes()
        header = MDD_HEADER.pack(frames.shape[0], frames.shape[1]) + times
        atomic_write(target, lambda f: _write_blocks(f, header, frames, ">f4"))


# -- validation shared by all formats -------------------------------------------------------


def check_frames(frames: np.ndarray, where: PathLike, *, first: int = 0) -> None:
    """Raise ApcaError naming ``where`` when frames is empty or holds NaN/Inf."""
    if frames.shape[0] == 0:
        raise ApcaError(f"{where}: empty animation: 0 frames")
    if frames.shape[1] == 0:
        raise ApcaError(f"{where}: empty animation: 0 vertices")
    # A float64 sum of float32 values cannot overflow, so it is finite iff every value is.
    with np.errstate(invalid="ignore"):  # inf + -inf is NaN: still flagged, no warning
        sums = frames.sum(axis=(1, 2), dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(sums))
    if bad.size:
        t = int(bad[0])
        v = int(np.flatnonzero(~np.isfinite(frames[t]).all(axis=1))[0])
        raise ApcaError(
            f"{where}: frame {first + t} (0-based) has NaN/Inf at vertex {v}: {frames[t, v].tolist()}"
        )


def check_faces(faces: np.ndarray, n_vertices: int, where: PathLike) -> Int[np.ndarray, "T 3"]:
    """Return faces as int32 [T, 3], or raise ApcaError naming ``where``."""
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ApcaError(f"{where}: faces must have shape [T, 3], got {list(faces.shape)}")
    if faces.dtype.kind not in "iu":
        raise ApcaError(f"{where}: faces must be integers, got dtype {faces.dtype}")
    if faces.size:
        lo, hi = int(faces.min()), int(faces.max())
        if lo < 0 or hi >= n_vertices:
            row = int(np.flatnonzero(((faces < 0) | (faces >= n_vertices)).any(axis=1))[0])
            raise ApcaError(
                f"{where}: face {row} {faces[row].tolist()} indexes outside the {n_vertices} vertices "
                f"(valid 0..{n_vertices - 1})"
            )
    return faces.astype(np.int32)


def _check_fps(fps: object, *, allow_none: bool) -> float | None:
    if fps is None and allow_none:
        return None
    if (
        isinstance(fps, bool)
        or not isinstance(fps, (int, float, np.floating, np.integer))
        or not (np.isfinite(fps) and fps > 0)
    ):
        raise ValueError(f"fps must be a positive finite number, e.g. 24.0, got {fps!r}")
    return float(fps)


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
                f"{text}: OBJ animations are written as a folder of frame_NNNN.obj files; give a folder"
            )
    elif suffix == ".obj" or p.is_dir() or glob.has_magic(text):
        return "obj"
    if not for_write and not p.exists():
        raise ApcaError(f"{text}: no such file or folder")
    raise ApcaError(
        f"{text}: unknown animation format {suffix or '(no suffix)'!r}; supported: {SUPPORTED}"
    )


def _open(path: pathlib.Path) -> io.BufferedIOBase:
    try:
        return open(path, "rb")
    except FileNotFoundError as err:
        raise ApcaError(f"{path}: no such file") from err
    except OSError as err:
        raise ApcaError(f"{path}: cannot read: {err.strerror or err}") from err


# -- PC2 and MDD ----------------------------------------------------------------------------


def _cache_layout(path: pathlib.Path, kind: str) -> tuple[int, int, int, str, float | None]:
    """Validate a PC2/MDD header and file size; return (F, V, data offset, dtype, fps)."""
    with _open(path) as f:
        size = os.fstat(f.fileno()).st_size
        header = PC2_HEADER if kind == "pc2" else MDD_HEADER
        head = f.read(header.size)
    if kind == "pc2" and head[:12] != PC2_MAGIC[: len(head)]:
        raise ApcaError(f"{path}: not a PC2 file: magic {head[:12]!r}, expected {PC2_MAGIC!r}")
    if len(head) < header.size:
        raise ApcaError(
            f"{path}: truncated {kind.upper()} header: expected {header.size} bytes, got {len(head)}"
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


def _read_cache(path: pathlib.Path, kind: str) -> Animation:
    n_frames, n_vertices, offset, dtype, fps = _cache_layout(path, kind)
    data = np.fromfile(path, dtype=dtype, count=n_frames * n_vertices * 3, offset=offset)
    if not data.dtype.isnative:  # swap in place: no second copy of a large cache
        data = data.byteswap(inplace=True).view(data.dtype.newbyteorder())
    frames = data.astype(np.float32, copy=False).reshape(n_frames, n_vertices, 3)
    check_frames(frames, path)
    return Animation(frames=frames, faces=None, fps=fps)


def _write_blocks(f: io.BufferedIOBase, header: bytes, frames: np.ndarray, dtype: str) -> None:
    f.write(header)
    flat = frames.reshape(-1)
    for start in range(0, flat.size, _WRITE_BLOCK_FLOATS):
        f.write(flat[start : start + _WRITE_BLOCK_FLOATS].astype(dtype).tobytes())


# -- .npz -----------------------------------------------------------------------------------

# What zipfile raises on damaged archives; it reports an unknown compression method with
# NotImplementedError and an encrypted member with RuntimeError.
_ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError, RuntimeError)


def _npz_open(path: pathlib.Path) -> zipfile.ZipFile:
    with _open(path) as f:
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
        with zf.open(name + ".npy") as fp:
            return np.lib.format.read_array(fp, allow_pickle=False)
    except KeyError:
        return None
    except (*_ZIP_ERRORS, ValueError) as err:
        raise ApcaError(f"{path}: cannot read array {name!r}: {err}") from err


def _npz_extras(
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


def _npz_vertices(path: pathlib.Path, zf: zipfile.ZipFile) -> _NpzVertices:
    """Open 'vertices' and check its .npy header against the member's stored size."""
    fmt = np.lib.format
    try:
        info = zf.getinfo("vertices.npy")
    except KeyError as err:
        names = [n.removesuffix(".npy") for n in zf.namelist()]
        raise ApcaError(
            f"{path}: no array 'vertices' (arrays: {', '.join(names) or 'none'})"
        ) from err
    try:
        fp = zf.open(info)
        version = fmt.read_magic(fp)
        readers = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}
        if version not in readers:
            raise ValueError(f"unsupported .npy version {version}")
        shape, fortran, dtype = readers[version](fp)
    except (*_ZIP_ERRORS, ValueError) as err:
        raise ApcaError(f"{path}: cannot read array 'vertices': {err}") from err
    try:
        return _check_npz_vertices(path, info, fp, shape, fortran, dtype)
    except ApcaError:
        fp.close()
        raise


def _check_npz_vertices(path, info, fp, shape, fortran, dtype) -> _NpzVertices:
    if len(shape) != 3 or shape[2] != 3:
        raise ApcaError(f"{path}: 'vertices' must have shape [F, V, 3], got {list(shape)}")
    if dtype.kind not in "iuf" or dtype.hasobject:
        raise ApcaError(f"{path}: 'vertices' must be real numbers, got dtype {dtype}")
    n_frames, n_vertices = int(shape[0]), int(shape[1])
    expected, stored = n_frames * n_vertices * 3 * dtype.itemsize, info.file_size - fp.tell()
    if stored != expected:
        problem = "truncated" if stored < expected else "trailing bytes in"
        raise ApcaError(
            f"{path}: {problem} 'vertices' {list(shape)}: expected {expected} bytes, got {stored}"
        )
    if n_frames == 0 or n_vertices == 0:
        raise ApcaError(f"{path}: empty animation: {n_frames} frames, {n_vertices} vertices")
    return _NpzVertices(fp, n_frames, n_vertices, dtype, fortran)


def _iter_npz(path: pathlib.Path, chunk_frames: int) -> Iterator[np.ndarray]:
    with _npz_open(path) as zf:
        member = _npz_vertices(path, zf)
        with member.fp:
            for start, block in member.blocks(path, chunk_frames):
                block = block.astype(np.float32)
                check_frames(block, path, first=start)
                yield block


def _read_npz(path: pathlib.Path) -> Animation:
    with _npz_open(path) as zf:
        member = _npz_vertices(path, zf)
        frames = np.empty((member.n_frames, member.n_vertices, 3), np.float32)
        with member.fp:
            frame_bytes = member.n_vertices * 3 * member.dtype.itemsize
            for start, block in member.blocks(path, max(1, _NPZ_READ_BYTES // frame_bytes)):
                frames[start : start + block.shape[0]] = block
        check_frames(frames, path)
        faces, fps = _npz_extras(path, zf, member.n_vertices)
    return Animation(frames=frames, faces=faces, fps=fps)


def _write_npz(
    f: io.BufferedIOBase, frames: np.ndarray, faces: np.ndarray | None, fps: float
) -> None:
    arrays = {"vertices": frames.astype(np.float32, copy=False), "fps": np.float64(fps)}
    if faces is not None:
        arrays["faces"] = faces.astype(np.int32, copy=False)
    np.savez(f, **arrays)


# -- atomic writes --------------------------------------------------------------------------


def temporary_sibling(target: pathlib.Path) -> pathlib.Path:
    """A fresh hidden name in the target's folder (same file system, so os.replace is atomic)."""
    return target.parent / f".{target.name}.{secrets.token_hex(6)}.tmp"


def atomic_write(target: pathlib.Path, write: Callable[[io.BufferedIOBase], None]) -> None:
    """Call write(file) on a temporary sibling, then rename it onto target.

    The temporary file is removed when write raises, so a failure leaves no partial file.
    Permissions follow the umask as for a plain open().
    """
    tmp = temporary_sibling(target)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as err:
        raise ApcaError(f"{target}: cannot write: {err.strerror or err}") from err
    done = False
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
        done = True
    except OSError as err:
        raise ApcaError(f"{target}: cannot write: {err.strerror or err}") from err
    finally:
        if not done:
            tmp.unlink(missing_ok=True)
