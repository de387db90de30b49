"""Fit a reconstructed mesh's vertices to the input cloud by plane quadrics (Garland &
Heckbert 1997), the vertex placement that QEM decimation gets for free.

An interpolating reconstruction puts its vertices on input points, which sit on the surface
but are not where a coarse mesh's vertices should be: on a curved patch the best vertex lies
off the surface so that the faces around it cut through it. Each input point is assigned to
its nearest vertex (a Voronoi region of the cloud), and the vertex moves to the minimiser of

    Σ_j (n_j · (v − p_j))²  +  λ · |v − v₀|²,     λ = regularization · (points in the region),

the squared distances to its points' tangent planes; λ holds the vertex where the planes do
not pin it (along a flat or cylindrical patch). The move is clamped to `max_shift` times the
distance to the nearest other vertex, so no face folds over. Measured on the Armadillo (50k
points, DSO 10 %, then reconstruct): RMS 7.5e-4 → 6.3e-4 of the diagonal; 3 %: 2.0e-3 → 1.7e-3;
bunny 3 %: 2.0e-3 → 1.6e-3.
"""

from __future__ import annotations

import numpy as np
import scipy.spatial
from jaxtyping import Float

from ._normals import estimate_normals
from ._types import ArrayLike, Points


def fit_vertices(
    vertices: Float[ArrayLike, "M 3"],
    points: Points,
    *,
    normals: Float[ArrayLike, "L 3"] | None = None,  # own name: a mismatch reaches the message
    k: int = 16,
    regularization: float = 0.01,
    max_shift: float = 0.5,
) -> Float[np.ndarray, "M 3"]:
    """Vertex positions float32 [M, 3] fitted to the cloud `points` [N, 3] (see the module).

    normals: unit normals of the points (orientation does not matter), or None to estimate
    them by PCA over `k` neighbours (3 ≤ k < N, e.g. 16). regularization: λ per point, > 0,
    e.g. 0.01 (dimensionless: a unit normal's quadric has trace 1). max_shift: largest move as
    a fraction of the distance to the nearest other vertex, ≥ 0, e.g. 0.5 (0 leaves the
    vertices where they are). Vertices that no point is nearest to stay where they are.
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
    if normals is None:
        n = estimate_normals(x, k=k, orient=False)[0].astype(np.float64)
    else:
        n = np.asarray(normals, dtype=np.float64)
        if n.shape != x.shape:
            raise ValueError(f"normals shape {n.shape} differs from points shape {x.shape}")
    tree = scipy.spatial.cKDTree(v0)
    region = tree.query(x)[1]
    m = len(v0)
    # Σ n nᵀ and Σ n (n · p) per region: one bincount per entry (np.add.at on [N, 3, 3] was
    # most of the time).
    d = np.sum(n * x, axis=1)
    a = np.empty((m, 3, 3))
    for r in range(3):
        for c in range(r, 3):
            a[:, r, c] = a[:, c, r] = np.bincount(region, weights=n[:, r] * n[:, c], minlength=m)
    c = np.stack([np.bincount(region, weights=n[:, r] * d, minlength=m) for r in range(3)], axis=1)
    lam = regularization * np.bincount(region, minlength=m).astype(np.float64)
    held = lam == 0
    lam[held] = 1.0
    v = np.linalg.solve(a + lam[:, None, None] * np.eye(3), (c + lam[:, None] * v0)[..., None])[..., 0]
    v[held] = v0[held]
    # Clamp the move: a vertex that passes its neighbour would fold the faces between them.
    spacing = tree.query(v0, k=2)[0][:, 1]
    shift = np.linalg.norm(v - v0, axis=1)
    limit = max_shift * spacing
    scale = np.where(shift > limit, limit / np.where(shift > 0, shift, 1.0), 1.0)
    return (v0 + scale[:, None] * (v - v0)).astype(np.float32)
