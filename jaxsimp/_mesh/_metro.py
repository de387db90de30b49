"""Metro-style two-sided surface error between a mesh and a reference mesh (thesis 3.6).

Cignoni, Rocchini & Scopigno, "Metro: measuring error on simplified surfaces", CGF 17(2), 1998.
Each surface is sampled (area-uniform points on its faces, plus all its vertices, where the
largest deviations of a piecewise-linear surface sit) and every sample is measured to the
other surface by an exact point-to-triangle distance. The figures are divided by the bounding
box diagonal of the reference.

The exact nearest triangle is found without a BVH library: a k-d tree holds points spread over
every triangle so that each point of triangle t lies within h_t of one of them. For a sample x
with exact distance d to the best of its K nearest tree points' triangles, any triangle not
among them is at least (distance to the K-th tree point) − max h away; where that bound does
not clear d, the sample is re-searched with a radius query.
"""

from __future__ import annotations

import numpy as np
import scipy.spatial
from jaxtyping import Float, Int

from .._types import ArrayLike

# Two meshes of unrelated sizes: each gets its own dimension names.
VerticesA, FacesA = Float[ArrayLike, "Va 3"], Int[ArrayLike, "Ta 3"]
VerticesRef, FacesRef = Float[ArrayLike, "Vr 3"], Int[ArrayLike, "Tr 3"]
_K = (16, 64)  # nearest tree points tried before a radius query
_CHUNK = 1 << 14  # query points per pass


def closest_points_on_triangles(
    x: Float[np.ndarray, "S 3"],
    a: Float[np.ndarray, "S 3"],
    b: Float[np.ndarray, "S 3"],
    c: Float[np.ndarray, "S 3"],
) -> Float[np.ndarray, "S 3"]:
    """Closest point of triangle (a_i, b_i, c_i) to x_i, row by row (Ericson, Real-Time
    Collision Detection, 5.1.5), float64. Degenerate triangles fall back to their edges."""
    ab, ac, ap = b - a, c - a, x - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = x - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = x - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    denom = va + vb + vc
    safe = np.where(denom != 0, denom, 1.0)
    v, w = vb / safe, vc / safe
    out = a + ab * v[:, None] + ac * w[:, None]
    # Regions are written from the least to the most specific so the last write wins.
    edge_bc = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    t = _ratio(d4 - d3, (d4 - d3) + (d5 - d6))
    out = np.where(edge_bc[:, None], b + (c - b) * t[:, None], out)
    edge_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    t = _ratio(d2, d2 - d6)
    out = np.where(edge_ac[:, None], a + ac * t[:, None], out)
    edge_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    t = _ratio(d1, d1 - d3)
    out = np.where(edge_ab[:, None], a + ab * t[:, None], out)
    out = np.where(((d6 >= 0) & (d5 <= d6))[:, None], c, out)
    out = np.where(((d3 >= 0) & (d4 <= d3))[:, None], b, out)
    out = np.where(((d1 <= 0) & (d2 <= 0))[:, None], a, out)
    return out


def _dot(u, v):
    return np.einsum("ij,ij->i", u, v)


def _ratio(num, den):
    return np.clip(num / np.where(den != 0, den, 1.0), 0.0, 1.0)


class TriangleIndex:
    """Exact nearest-triangle queries over one mesh (see the module docstring)."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self.tri = vertices[faces]
        edges = np.linalg.norm(self.tri - np.roll(self.tri, 1, axis=1), axis=-1)
        longest = edges.max(axis=1)
        # Finer than the typical edge, so a surface sample's K nearest tree points usually
        # already prove the answer exact (few fall back to the slow radius query).
        h = max(float(np.median(longest)) / 3.0, 1e-300)
        levels = np.clip(np.ceil(longest / h).astype(np.int64), 1, 64)
        pts, owner = [], []
        for m in np.unique(levels):
            ids = np.flatnonzero(levels == m)
            i, j = np.meshgrid(np.arange(m + 1), np.arange(m + 1), indexing="ij")
            keep = i + j <= m
            bary = np.stack([m - i[keep] - j[keep], i[keep], j[keep]], 1) / m
            pts.append(np.einsum("gk,tkc->tgc", bary, self.tri[ids]).reshape(-1, 3))
            owner.append(np.repeat(ids, len(bary)))
        self.owner = np.concatenate(owner)
        self.tree = scipy.spatial.cKDTree(np.concatenate(pts))
        # Every point of a triangle with longest edge L is within L/√3 of one of its vertices.
        self.slack = float((longest / levels).max() / np.sqrt(3.0))

    def distances(self, x: np.ndarray) -> np.ndarray:
        """Exact distance from each point x [S, 3] to the nearest triangle, [S]."""
        # In chunks: each holds [chunk, 64] neighbour arrays and their closest points, which
        # for 100k samples at once peaked near 2 GB.
        return np.concatenate(
            [self._distances(x[s : s + _CHUNK]) for s in range(0, len(x), _CHUNK)] or [np.zeros(0)]
        )

    def _distances(self, x: np.ndarray) -> np.ndarray:
        best = np.full(len(x), np.inf)
        unsure = np.arange(len(x))
        for k in _K:
            k = min(k, len(self.owner))
            near, slot = self.tree.query(x[unsure], k=k, workers=-1)
            near, slot = near.reshape(-1, k), slot.reshape(-1, k)
            # Neighbouring tree points mostly share a triangle: measure each pair once.
            tris = np.sort(self.owner[slot], axis=1)
            first = np.ones_like(tris, dtype=bool)
            first[:, 1:] = tris[:, 1:] != tris[:, :-1]
            rows, cols = np.nonzero(first)
            d = self._exact(x[unsure[rows]], tris[rows, cols])
            starts = np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])
            best[unsure] = np.minimum(best[unsure], np.minimum.reduceat(d, starts))
            unsure = unsure[near[:, -1] - self.slack < best[unsure]]
            if len(unsure) == 0 or k == len(self.owner):
                return best
        if len(unsure):
            hits = self.tree.query_ball_point(x[unsure], best[unsure] + self.slack, workers=-1)
            counts = np.array([len(h) for h in hits])
            rows = np.repeat(unsure, counts)
            tris = self.owner[np.concatenate(hits).astype(np.int64)]
            d = self._exact(x[rows], tris)
            np.minimum.at(best, rows, d)
        return best

    def _exact(self, x, tris):
        t = self.tri[tris]
        return np.linalg.norm(x - closest_points_on_triangles(x, t[:, 0], t[:, 1], t[:, 2]), axis=1)


def sample_surface(
    vertices: VerticesA, faces: FacesA, *, count: int, seed: int = 0
) -> Float[np.ndarray, "S 3"]:
    """`count` points drawn uniformly by area on the triangles (fixed `seed`: reproducible)."""
    v, f = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    tri = v[f]
    if not np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum() > 0:
        raise ValueError("faces have zero total area")
    import trimesh  # only the error reports sample surfaces; 1-2 s to import

    return trimesh.sample.sample_surface(trimesh.Trimesh(v, f, process=False), count, seed=seed)[0]


def _samples(vertices: np.ndarray, faces: np.ndarray, count: int, seed: int) -> np.ndarray:
    # Vertices too: the largest deviations of a piecewise-linear surface sit there.
    return np.concatenate(
        [sample_surface(vertices, faces, count=count, seed=seed), vertices[np.unique(faces)]]
    )


def mesh_error(
    mesh_a_vertices: VerticesA,
    mesh_a_faces: FacesA,
    ref_vertices: VerticesRef,
    ref_faces: FacesRef,
    *,
    samples: int = 100_000,
    seed: int = 0,
) -> dict[str, float]:
    """Two-sided Metro error of mesh A against the reference, / the reference bbox diagonal.

    samples: area-uniform samples per surface (plus its vertices), ≥ 1, e.g. 100_000.
    Returns {"hausdorff", "rms", "mean"} (both directions together: max, root of the mean
    square over all samples of both sides, mean) and per direction "max_a_to_ref",
    "rms_a_to_ref", "mean_a_to_ref", "max_ref_to_a", "rms_ref_to_a", "mean_ref_to_a",
    plus "diagonal" (absolute, in the reference's units).
    """
    if samples < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    va = np.asarray(mesh_a_vertices, dtype=np.float64)
    fa = np.asarray(mesh_a_faces, dtype=np.int64)
    vr = np.asarray(ref_vertices, dtype=np.float64)
    fr = np.asarray(ref_faces, dtype=np.int64)
    for name, v, f in (("mesh_a", va, fa), ("ref", vr, fr)):
        if len(f) == 0:
            raise ValueError(f"{name}_faces is empty")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"{name}_faces index outside [0, {len(v)}): {f.min()}..{f.max()}")
    used = vr[np.unique(fr)]
    diagonal = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
    scale = 1.0 / diagonal if diagonal > 0 else 1.0
    a_to_ref = TriangleIndex(vr, fr).distances(_samples(va, fa, samples, seed)) * scale
    ref_to_a = TriangleIndex(va, fa).distances(_samples(vr, fr, samples, seed + 1)) * scale
    both = np.concatenate([a_to_ref, ref_to_a])
    out = {
        "hausdorff": float(both.max()),
        "rms": float(np.sqrt(np.mean(both**2))),
        "mean": float(both.mean()),
    }
    for tag, d in (("a_to_ref", a_to_ref), ("ref_to_a", ref_to_a)):
        out |= {
            f"max_{tag}": float(d.max()),
            f"rms_{tag}": float(np.sqrt(np.mean(d**2))),
            f"mean_{tag}": float(d.mean()),
        }
    out["diagonal"] = diagonal
    return out
