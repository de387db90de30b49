"""Metro-style error of a simplified point set or a reconstructed surface against a reference
mesh (thesis §3.6; Cignoni et al. 1998, "Metro: measuring error on simplified surfaces").

Definitions (DESIGN.md §2; every figure is divided by the reference bounding-box diagonal):
- offset: distance from each output point to the reference surface (exact point-triangle
  distance); RMS and max.
- coverage: distance from a dense, area-uniform random sampling of the reference surface to
  the nearest output point; RMS and max.
- Hausdorff = max(offset max, coverage max).
For two surfaces (`surface_error`) both directions are exact point-to-surface distances of
area-uniform samples; rms = √(mean of both mean squares), max = the two-sided Hausdorff.
"""

from __future__ import annotations

import numpy as np
from jaxtyping import Float, Int
from scipy.spatial import cKDTree

from ._types import ArrayLike, Faces, Points

# Own dimension names: the point set, the mesh and the reference differ in size.
Vertices = Float[ArrayLike, "V 3"]
RefVertices = Float[ArrayLike, "W 3"]
RefFaces = Int[ArrayLike, "U 3"]

_CHUNK = 32768
_CANDIDATES = 12


def sample_surface(vertices: Points, faces: Faces, *, count: int, seed: int = 0) -> Float[np.ndarray, "S 3"]:
    """`count` points drawn uniformly by area on the triangles (fixed `seed`: reproducible)."""
    v = np.asarray(vertices, dtype=np.float64)
    tri = v[np.asarray(faces)]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    if not area.sum() > 0:
        raise ValueError("faces have zero total area")
    rng = np.random.default_rng(seed)
    pick = rng.choice(area.shape[0], size=count, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(count)), rng.random(count)
    a, b, c = tri[pick, 0], tri[pick, 1], tri[pick, 2]
    return (1 - r1)[:, None] * a + (r1 * (1 - r2))[:, None] * b + (r1 * r2)[:, None] * c


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Squared distance from p [..., 3] to triangles (a, b, c) [..., 3] (Ericson 2005, §5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.sum(ab * ap, -1), np.sum(ac * ap, -1)
    bp = p - b
    d3, d4 = np.sum(ab * bp, -1), np.sum(ac * bp, -1)
    cp = p - c
    d5, d6 = np.sum(ab * cp, -1), np.sum(ac * cp, -1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_in = np.where(denom != 0, vb / denom, 0.0)
        w_in = np.where(denom != 0, vc / denom, 0.0)
        t_ab = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        t_ac = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        t_bc = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
    q = a + v_in[..., None] * ab + w_in[..., None] * ac
    q = np.where(((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0))[..., None], b + t_bc[..., None] * (c - b), q)
    q = np.where(((vb <= 0) & (d2 >= 0) & (d6 <= 0))[..., None], a + t_ac[..., None] * ac, q)
    q = np.where(((vc <= 0) & (d1 >= 0) & (d3 <= 0))[..., None], a + t_ab[..., None] * ab, q)
    q = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, q)
    q = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, q)
    q = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, q)
    return np.sum((p - q) ** 2, -1)


class _MeshDistance:
    """Exact distance to a triangle mesh, searched among the triangles nearest by centroid
    and all triangles around the nearest vertex (exact for any closest point inside those)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.v = np.asarray(vertices, dtype=np.float64)
        self.f = np.asarray(faces, dtype=np.int64)
        self.tri = self.v[self.f]
        self.centroids = cKDTree(self.tri.mean(axis=1))
        used = np.unique(self.f)
        self.vertex_tree = cKDTree(self.v[used])
        self.used = used
        # Vertex → incident faces, padded with the vertex's first face.
        flat = self.f.reshape(-1)
        order = np.argsort(flat, kind="stable")
        start = np.searchsorted(flat[order], np.arange(self.v.shape[0]))
        degree = np.bincount(flat, minlength=self.v.shape[0])
        width = int(degree.max())
        slots = start[:, None] + np.minimum(np.arange(width)[None], np.maximum(degree, 1)[:, None] - 1)
        self.ring = (order[np.minimum(slots, flat.size - 1)] // 3).astype(np.int64)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, dtype=np.float64)
        out = np.empty(p.shape[0])
        k = min(_CANDIDATES, self.f.shape[0])
        for s in range(0, p.shape[0], _CHUNK):
            q = p[s : s + _CHUNK]
            _, near = self.centroids.query(q, k=k, workers=-1)
            near = near.reshape(q.shape[0], k)
            _, vid = self.vertex_tree.query(q, workers=-1)
            cand = np.concatenate([near, self.ring[self.used[vid]]], axis=1)
            t = self.tri[cand]
            d2 = _closest_on_triangles(q[:, None, :], t[..., 0, :], t[..., 1, :], t[..., 2, :])
            out[s : s + _CHUNK] = np.sqrt(d2.min(axis=1))
        return out


def point_to_mesh_distance(points: Points, vertices: Vertices, faces: Faces) -> Float[np.ndarray, "N"]:
    """Distance from each point to the surface of the triangle mesh (input units)."""
    return _MeshDistance(np.asarray(vertices), np.asarray(faces))(np.asarray(points))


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
        raise ValueError(f"{name} faces index outside [0, {v.shape[0]}): range [{f.min()}, {f.max()}]")
    return v, f


def point_set_error(
    points: Points, ref_vertices: Vertices, ref_faces: Faces, *, samples: int = 200_000, seed: int = 0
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
    offset = _MeshDistance(v, f)(p) / diag
    dense = sample_surface(v, f, count=samples, seed=seed)
    coverage = cKDTree(p).query(dense, workers=-1)[0] / diag
    return {
        "offset_rms": _rms(offset),
        "offset_max": float(offset.max()),
        "coverage_rms": _rms(coverage),
        "coverage_max": float(coverage.max()),
        "hausdorff": float(max(offset.max(), coverage.max())),
    }


def surface_error(
    vertices: Vertices, faces: Faces, ref_vertices: RefVertices, ref_faces: RefFaces, *, samples: int = 200_000, seed: int = 0
) -> dict[str, float]:
    """Two-sided surface distance of a mesh to a reference mesh (module doc).

    Returns {"forward_rms", "forward_max" (mesh → reference), "backward_rms", "backward_max"
    (reference → mesh), "rms", "hausdorff"}, each a fraction of the reference diagonal.
    """
    v, f = _check_mesh(vertices, faces, "mesh")
    rv, rf = _check_mesh(ref_vertices, ref_faces, "reference")
    if samples < 1:
        raise ValueError(f"samples must be ≥ 1, got {samples}")
    diag = _diagonal(rv)
    fwd = _MeshDistance(rv, rf)(sample_surface(v, f, count=samples, seed=seed)) / diag
    bwd = _MeshDistance(v, f)(sample_surface(rv, rf, count=samples, seed=seed + 1)) / diag
    return {
        "forward_rms": _rms(fwd),
        "forward_max": float(fwd.max()),
        "backward_rms": _rms(bwd),
        "backward_max": float(bwd.max()),
        "rms": float(np.sqrt(0.5 * (np.mean(fwd * fwd) + np.mean(bwd * bwd)))),
        "hausdorff": float(max(fwd.max(), bwd.max())),
    }
