"""Metro-style error of a simplified point set or a reconstructed surface against a reference
mesh (thesis §3.6; Cignoni et al. 1998, "Metro: measuring error on simplified surfaces").

Definitions (every figure is divided by the reference bounding-box diagonal):
- offset: distance from each output point to the reference surface (exact point-triangle
  distance); RMS and max.
- coverage: distance from a dense, area-uniform random sampling of the reference surface to
  the nearest output point; RMS and max.
- Hausdorff = max(offset max, coverage max).
Surface sampling and the exact point-to-triangle search are `_metro.py`'s; for two surfaces
use `mesh_error` there.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float
from scipy.spatial import cKDTree

from .._types import ArrayLike, Faces, Points
from ._metro import TriangleIndex, sample_surface

# Own dimension names: the point set, the mesh and the reference differ in size.
Vertices = Float[ArrayLike, "V 3"]


def point_to_mesh_distance(
    points: Points, vertices: Vertices, faces: Faces
) -> Float[np.ndarray, N]:
    """Exact distance from each point to the surface of the triangle mesh (input units)."""
    return TriangleIndex(np.asarray(vertices, np.float64), np.asarray(faces, np.int64)).distances(
        np.asarray(points, np.float64)
    )


def _rms(d: np.ndarray) -> float:
    return float(np.sqrt(np.mean(d * d)))


def _diagonal(v: np.ndarray) -> float:
    return float(np.linalg.norm(v.max(0) - v.min(0))) or 1.0


def _check_mesh(vertices: ArrayLike, faces: ArrayLike, name: str) -> tuple[np.ndarray, np.ndarray]:
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] == 0:
        raise ValueError(f"{name} vertices must have shape [V, 3] with V ≥ 1, got {v.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
        raise ValueError(f"{name} faces must have shape [T, 3] with T ≥ 1, got {f.shape}")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise ValueError(
            f"{name} faces index outside [0, {v.shape[0]}): range [{f.min()}, {f.max()}]"
        )
    return v, f


def point_set_error(
    points: Points,
    ref_vertices: Vertices,
    ref_faces: Faces,
    *,
    samples: int = 200_000,
    seed: int = 0,
) -> dict[str, float]:
    """Offset, coverage and Hausdorff of a point set against a reference mesh (module doc).

    Args:
        points: [M, 3] output points, M ≥ 1.
        ref_vertices, ref_faces: the reference surface.
        samples: reference-surface samples for coverage, e.g. 200_000 (≥ 1).
        seed: sampling seed.

    Returns {"offset_rms", "offset_max", "coverage_rms", "coverage_max", "hausdorff"}, each
    a fraction of the reference bounding-box diagonal (e.g. 0.007 for 0.7 %).
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise ValueError(f"points must have shape [M, 3] with M ≥ 1, got {p.shape}")
    if samples < 1:
        raise ValueError(f"samples must be ≥ 1, got {samples}")
    v, f = _check_mesh(ref_vertices, ref_faces, "reference")
    diag = _diagonal(v)
    offset = TriangleIndex(v, f.astype(np.int64)).distances(p) / diag
    dense = sample_surface(v, f, count=samples, seed=seed)
    coverage = cKDTree(p).query(dense, workers=-1)[0] / diag
    return {
        "offset_rms": _rms(offset),
        "offset_max": float(offset.max()),
        "coverage_rms": _rms(coverage),
        "coverage_max": float(coverage.max()),
        "hausdorff": float(max(offset.max(), coverage.max())),
    }
