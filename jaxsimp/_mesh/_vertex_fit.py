"""Fit a reconstructed mesh's vertices to the input cloud by plane quadrics (Garland &
Heckbert 1997), the vertex placement that QEM decimation gets for free.

An interpolating reconstruction puts its vertices on input points, which sit on the surface
but are not where a coarse mesh's vertices should be: on a curved patch the best vertex lies
off the surface so that the faces around it cut through it. Each input point is assigned to
its nearest vertex (a Voronoi region of the cloud), and the vertex moves to the minimiser of

    Σ_j (n_j · (v − p_j))²  +  λ · |v − v₀|²,     λ = regularization · (points in the region),

the squared distances to its points' tangent planes; λ holds the vertex where the planes do
not pin it (along a flat or cylindrical patch). Two passes by default: the regions are
re-assigned to the moved vertices. The total move is clamped to `max_shift` times the distance
to the nearest other vertex and, given the faces, backed off where a face would turn over
(Armadillo 10 %: 46 of 9,948 faces otherwise). Measured on the Armadillo (50k points, DSO
10 %, then reconstruct), RMS of the diagonal: 7.5e-4 → 6.3e-4 with one pass at λ 0.01, 5.9e-4
with two at 0.005; 3 %: 2.0e-3 → 1.66e-3; bunny 3 %: 2.0e-3 → 1.56e-3.
"""

from __future__ import annotations

import numpy as np
import scipy.spatial
from jaxtyping import Float, Int

from .._points._normals import estimate_normals
from .._types import ArrayLike, Points
from ._topology import face_normals


def fit_vertices(
    vertices: Float[ArrayLike, "M 3"],
    points: Points,
    *,
    faces: Int[ArrayLike, "T 3"] | None = None,
    normals: Float[ArrayLike, "L 3"] | None = None,  # own name: a mismatch reaches the message
    k: int = 16,
    regularization: float = 0.005,
    max_shift: float = 0.75,
    iterations: int = 2,
) -> Float[np.ndarray, "M 3"]:
    """Vertex positions float32 [M, 3] fitted to the cloud `points` [N, 3] (see the module).

    faces: the mesh's triangles [T, 3], or None; given, no face turns over: the moves of a
    turned face's vertices are halved (at last undone) until none is.
    normals: unit normals of the points (orientation does not matter), or None to estimate
    them by PCA over `k` neighbours (3 ≤ k < N, e.g. 16). regularization: λ per point, > 0,
    e.g. 0.005 (dimensionless: a unit normal's quadric has trace 1), each pass regularised
    towards the last. max_shift: largest total move as a fraction of the input vertex's
    distance to its nearest other vertex, ≥ 0, e.g. 0.75 (0 leaves the vertices where they
    are). iterations: passes of region assignment and solve, ≥ 1, e.g. 2. Vertices that no
    point is nearest to stay where they are.
    """
    v0 = np.asarray(vertices, dtype=np.float64)
    x = np.asarray(points, dtype=np.float64)
    if v0.ndim != 2 or v0.shape[1] != 3 or len(v0) < 2:
        raise ValueError(f"vertices must be [M >= 2, 3], got shape {v0.shape}")
    if x.ndim != 2 or x.shape[1] != 3 or len(x) == 0:
        raise ValueError(f"points must be [N >= 1, 3], got shape {x.shape}")
    if not regularization > 0:
        raise ValueError(f"regularization must be > 0, got {regularization}")
    if not max_shift >= 0:
        raise ValueError(f"max_shift must be >= 0, got {max_shift}")
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    f = None if faces is None else np.asarray(faces, dtype=np.int64)
    if (
        f is not None
        and f.size
        and (f.ndim != 2 or f.shape[1] != 3 or f.min() < 0 or f.max() >= len(v0))
    ):
        raise ValueError(
            f"faces must be [T, 3] indices in [0, {len(v0)}), got shape {f.shape}, "
            f"range {f.min()}..{f.max()}"
        )
    if normals is None:
        n = estimate_normals(x, k=k, orient=False)[0].astype(np.float64)
    else:
        n = np.asarray(normals, dtype=np.float64)
        if n.shape != x.shape:
            raise ValueError(f"normals shape {n.shape} differs from points shape {x.shape}")
    # A vertex that passes its neighbour would fold the faces between them: the total move is
    # clamped against the spacing of the input vertices.
    limit = max_shift * scipy.spatial.cKDTree(v0).query(v0, k=2)[0][:, 1]
    d = np.sum(n * x, axis=1)
    v = v0
    for _ in range(iterations):
        # Regions follow the moved vertices: the second pass gathers better-matched points.
        step = _solve(v, x, n, d, regularization) - v0
        shift = np.linalg.norm(step, axis=1)
        v = (
            v0
            + np.where(shift > limit, limit / np.where(shift > 0, shift, 1.0), 1.0)[:, None] * step
        )
    if f is not None:
        v = _unfold(v0, v, f.reshape(-1, 3))
    return v.astype(np.float32)


def _unfold(v0: np.ndarray, v: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """v with the moves of the vertices of turned-over faces halved, then undone, until no
    face's normal points against its normal at v0 (with every vertex back at v0 none does)."""
    before = face_normals(v0, faces)
    scale = np.ones(len(v0))
    for attempt in range(_BACKTRACKS + len(v0)):
        moved = v0 + scale[:, None] * (v - v0)
        turned = np.einsum("ij,ij->i", before, face_normals(moved, faces)) <= 0
        turned &= np.any(scale[faces] > 0, axis=1)  # a face of unmoved vertices is as it was
        if not turned.any():
            return moved
        # Halve first; after _BACKTRACKS halvings, put the vertices back where they were.
        scale[faces[turned].ravel()] *= 0.5 if attempt < _BACKTRACKS else 0.0
    return v0


_BACKTRACKS = 4


def _solve(
    v0: np.ndarray, x: np.ndarray, n: np.ndarray, d: np.ndarray, regularization: float
) -> np.ndarray:
    """One regularised plane-quadric solve per vertex over the points nearest it."""
    region = scipy.spatial.cKDTree(v0).query(x, workers=-1)[1]
    m = len(v0)
    # Σ n nᵀ and Σ n (n · p) per region: one bincount per entry (np.add.at on [N, 3, 3] was
    # most of the time).
    a = np.empty((m, 3, 3))
    for r in range(3):
        for c in range(r, 3):
            a[:, r, c] = a[:, c, r] = np.bincount(region, weights=n[:, r] * n[:, c], minlength=m)
    c = np.stack([np.bincount(region, weights=n[:, r] * d, minlength=m) for r in range(3)], axis=1)
    lam = regularization * np.bincount(region, minlength=m).astype(np.float64)
    held = lam == 0
    lam[held] = 1.0
    v = np.linalg.solve(a + lam[:, None, None] * np.eye(3), (c + lam[:, None] * v0)[..., None])[
        ..., 0
    ]
    v[held] = v0[held]
    return v
