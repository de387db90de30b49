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


def kg_error(original: Frames, decoded: OtherFrames) -> float:
    """KG error in percent, e.g. 0.5 for a good lossy encode; 0 for a lossless one."""
    x, y = _as_pair(original, decoded)
    centred = x - x.mean(axis=1, keepdims=True)
    denom = np.linalg.norm(centred)
    if denom == 0.0:
        return 0.0 if np.array_equal(x, y) else float("inf")
    return float(100.0 * np.linalg.norm(x - y) / denom)


def vertex_errors(original: Frames, decoded: OtherFrames) -> dict[str, float]:
    """RMS and max Euclidean vertex error in percent of the bounding-box diagonal of `original`."""
    x, y = _as_pair(original, decoded)
    dist = np.linalg.norm(x - y, axis=-1)
    diag = bbox_diagonal(x) or 1.0
    return {
        "rms": float(100.0 * np.sqrt(np.mean(dist**2)) / diag),
        "max": float(100.0 * dist.max() / diag),
    }


def bpvf(n_bytes: int, n_frames: int, n_vertices: int) -> float:
    """Rate in bits per vertex per frame, e.g. 96.0 for raw float32 xyz."""
    if n_frames <= 0 or n_vertices <= 0:
        raise ValueError(f"n_frames and n_vertices must be positive, got {n_frames}, {n_vertices}")
    return 8.0 * n_bytes / (n_frames * n_vertices)


def animation_errors(original: Frames, decoded: OtherFrames) -> dict[str, float]:
    """KG, RMS and max error in one call: {"kg", "rms", "max"}, each in percent."""
    return {"kg": kg_error(original, decoded), **vertex_errors(original, decoded)}
