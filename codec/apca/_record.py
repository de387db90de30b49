"""The decoded content of a .apca file: a frozen record of dequantised NumPy arrays.

A record describes the animation P_t = A_t (M + sum_i c_{t,i} B_i) per axis:
for axis a in (x, y, z), Y_t[:, a] = mean[:, a] + coeffs[a][t] @ bases[a], and the frame is
X_t = Y_t @ affine[t, :3, :3].T + affine[t, :3, 3].
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

AXES = ("x", "y", "z")


@dataclasses.dataclass(frozen=True, eq=False)
class Record:
    """Dequantised parameters of one compressed animation.

    Attributes:
        mean: float64 [V, 3], the mean normalised shape M (same units as the input).
        bases: per axis a float64 [k_a, V] array; row i is basis B_{a,i} (k_a may be 0).
        coeffs: per axis a float64 [F, k_a] array; c_{t,a,i} weighs B_{a,i} in frame t.
        affine: float64 [F, 4, 4], per-frame affine A_t (column vectors, last row 0 0 0 1).
        faces: int32 [T, 3] triangle indices into the V vertices, or None.
        fps: frames per second of playback, e.g. 24.0.
        metadata: user metadata (str keys; msgpack-representable values).
        params: the encoder's parameters as stored in the file (informative).
    """

    mean: np.ndarray
    bases: tuple[np.ndarray, np.ndarray, np.ndarray]
    coeffs: tuple[np.ndarray, np.ndarray, np.ndarray]
    affine: np.ndarray
    faces: np.ndarray | None = None
    fps: float = 24.0
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    params: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.affine.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.mean.shape[0])

    @property
    def n_bases(self) -> tuple[int, int, int]:
        return tuple(int(b.shape[0]) for b in self.bases)  # type: ignore[return-value]
