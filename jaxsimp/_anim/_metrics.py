"""Animation error metrics; benchmarks and the `apca` tool report all of them.

- KG error (Karni & Gotsman 2004, meshcompression.org reading):
  KG = 100 · ‖X − X̂‖_F / ‖X − E(X)‖_F, E(X) = each frame's vertex centroid.
- RMS and max vertex error, divided by the bounding-box diagonal of all frames, in percent.
- Rate: bits per vertex per frame, bpvf = 8 · bytes / (V · F); raw float32 is 96.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

from .._types import ArrayLike, Frames

# Its own dimension names, so that a shape mismatch reaches our message naming both shapes.
OtherFrames = Float[ArrayLike, "G W 3"]


def _as_pair(original: Frames, decoded: OtherFrames) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(original, dtype=np.float64)
    y = np.asarray(decoded, dtype=np.float64)
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ValueError(f"original must have shape [F, V, 3], got {x.shape}")
    if y.shape != x.shape:
        raise ValueError(f"decoded shape {y.shape} differs from original shape {x.shape}")
    return x, y


def bbox_diagonal(frames: Frames) -> float:
    """Length of the diagonal of the bounding box of all vertices of all frames."""
    x = np.asarray(frames, dtype=np.float64).reshape(-1, 3)
    return float(np.linalg.norm(x.max(axis=0) - x.min(axis=0)))


class ErrorSums:
    """Running sums behind KG, RMS and max error, added block by block of frames.

    `kg_error`, `vertex_errors` and `animation_errors` are one `add` of the whole clip; an
    input streamed in chunks of frames adds each chunk with the decoded frames it stands for,
    e.g. ``sums.add(chunk, apca.decode_frames(record, start, start + len(chunk)))``, so it
    holds one chunk at a time. Sums are float64.
    """

    def __init__(self) -> None:
        self.squared_error = 0.0  # Σ ‖x − x̂‖² over vertices and frames
        self.worst_squared = 0.0  # max ‖x − x̂‖²
        self.spread = 0.0  # Σ ‖x − x̄_t‖², x̄_t each frame's centroid (KG's denominator)
        self.count = 0  # vertex-frames
        self.low = np.full(3, np.inf)
        self.high = np.full(3, -np.inf)

    def add(self, original: Frames, decoded: OtherFrames) -> ErrorSums:
        """Add frames `original` [f, V, 3] and their reconstruction `decoded` (same shape)."""
        x, y = _as_pair(original, decoded)
        d2 = ((x - y) ** 2).sum(axis=-1)
        centred = x - x.mean(axis=1, keepdims=True)
        self.squared_error += float(d2.sum())
        self.worst_squared = max(self.worst_squared, float(d2.max(initial=0.0)))
        self.spread += float(np.vdot(centred, centred))
        self.count += d2.size
        if x.size:
            self.low = np.minimum(self.low, x.min(axis=(0, 1)))
            self.high = np.maximum(self.high, x.max(axis=(0, 1)))
        return self

    def kg(self) -> float:
        """KG error in percent (0 for a lossless reconstruction of a static clip, else inf)."""
        if self.spread == 0.0:
            return 0.0 if self.squared_error == 0.0 else float("inf")
        return float(100.0 * np.sqrt(self.squared_error / self.spread))

    def vertex_errors(self) -> dict[str, float]:
        """{"rms", "max"}: vertex errors in percent of the bounding-box diagonal of all frames."""
        diag = float(np.linalg.norm(self.high - self.low)) if self.count else 0.0
        diag = diag or 1.0
        return {
            "rms": float(100.0 * np.sqrt(self.squared_error / max(self.count, 1)) / diag),
            "max": float(100.0 * np.sqrt(self.worst_squared) / diag),
        }

    def errors(self) -> dict[str, float]:
        """{"kg", "rms", "max"}, each in percent, as `animation_errors` returns them."""
        return {"kg": self.kg(), **self.vertex_errors()}


def kg_error(original: Frames, decoded: OtherFrames) -> float:
    """KG error in percent, e.g. 0.5 for a good lossy encode; 0 for a lossless one."""
    return ErrorSums().add(original, decoded).kg()


def vertex_errors(original: Frames, decoded: OtherFrames) -> dict[str, float]:
    """RMS and max Euclidean vertex error in percent of the bounding-box diagonal of `original`."""
    return ErrorSums().add(original, decoded).vertex_errors()


def bpvf(n_bytes: int, n_frames: int, n_vertices: int) -> float:
    """Rate in bits per vertex per frame, e.g. 96.0 for raw float32 xyz."""
    if n_frames <= 0 or n_vertices <= 0:
        raise ValueError(f"n_frames and n_vertices must be positive, got {n_frames}, {n_vertices}")
    return 8.0 * n_bytes / (n_frames * n_vertices)


def animation_errors(original: Frames, decoded: OtherFrames) -> dict[str, float]:
    """KG, RMS and max error in one call: {"kg", "rms", "max"}, each in percent."""
    return ErrorSums().add(original, decoded).errors()
