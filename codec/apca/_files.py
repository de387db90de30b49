"""What every reader and writer of animations shares: the `Animation` record, its checks, atomic
writes.

An animation is X[F, V, 3] float32 (frame, vertex, xyz) plus optional triangles [T, 3]
(0-based int32, shared by every frame) and a frame rate. Writes are atomic: a temporary file
(or folder, for OBJ) beside the target, then os.replace; a failed write leaves neither a
partial file nor the temporary one, and one that a killed process left is removed by the next
write of the same target (`jaxsimp.internal.remove_stale_temporaries`).
"""

from __future__ import annotations

import dataclasses
import io
import os
import pathlib
from collections.abc import Callable

import numpy as np
from jaxtyping import Float, Int

from ._errors import ApcaError

PathLike = str | os.PathLike
# Shape-annotated array types of apca's signatures (NumPy arrays; jaxtyping does not load JAX).
Frames = Float[np.ndarray, "F V 3"]
Faces = Int[np.ndarray, "T 3"]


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
            f"{where}: frame {first + t} (0-based) has NaN/Inf at vertex {v}: "
            f"{frames[t, v].tolist()}"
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
                f"{where}: face {row} {faces[row].tolist()} indexes outside the {n_vertices} "
                "vertices "
                f"(valid 0..{n_vertices - 1})"
            )
    return faces.astype(np.int32)


def check_fps(fps: object, *, allow_none: bool) -> float | None:
    if fps is None and allow_none:
        return None
    if (
        isinstance(fps, bool)
        or not isinstance(fps, (int, float, np.floating, np.integer))
        or not (np.isfinite(fps) and fps > 0)
    ):
        raise ValueError(f"fps must be a positive finite number, e.g. 24.0, got {fps!r}")
    return float(fps)


def opening(path: pathlib.Path) -> io.BufferedIOBase:
    """`path` opened for binary reading; errors name the file."""
    try:
        return open(path, "rb")
    except FileNotFoundError as err:
        raise ApcaError(f"{path}: no such file") from err
    except OSError as err:
        raise ApcaError(f"{path}: cannot read: {err.strerror or err}") from err


# -- atomic writes --------------------------------------------------------------------------


def atomic_write(target: pathlib.Path, write: Callable[[io.BufferedIOBase], None]) -> None:
    """Call write(file) on a temporary sibling, then rename it onto target
    (`jaxsimp.internal.atomic_write`); an `OSError` becomes an `ApcaError` naming the target.

    The temporary file is removed when write raises, so a failure leaves no partial file.
    """
    from jaxsimp.internal import atomic_write as write_atomically

    try:
        write_atomically(target, write)
    except OSError as err:
        raise ApcaError(f"{target}: cannot write: {err.strerror or err}") from err
