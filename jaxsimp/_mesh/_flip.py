"""Error-driven edge flips: the connectivity a reconstruction of few points should have.

Based on: Dyn, Levin & Rippa, "Data dependent triangulations for piecewise linear
interpolation", IMA J. Numer. Anal. 10, 1990 — here with the input cloud as the data.

A locally Delaunay triangulation of sparse points is isotropic; on a curved patch (a limb, a
toe) the edges that follow the direction of least curvature cut far less through the surface.
Every input point is assigned to its nearest vertex; each pass measures for every interior
edge how much flipping it lowers the squared distance of the points of its two vertices to the
quad's two faces (`_flip_kernel`), and flips the best edges, each face at most once a pass,
where the new diagonal is not an edge yet and neither new face turns more than `max_turn` from
the old pair (a larger turn lets a flip fold the surface where the points do not see it).
Flips run after `fit_vertices`, so edges are judged against the vertices as they end up.
Measured gains and the `max_turn` sweep: benchmarks/results/mesh_notes.txt.
"""

from __future__ import annotations

import numpy as np
import scipy.spatial
from jaxtyping import Float, Int

from .._keys import unique_keys
from .._types import ArrayLike, Points
from ._topology import edge_keys, half_edges


def flip_edges(
    vertices: Float[ArrayLike, "M 3"],
    faces: Int[ArrayLike, "T 3"],
    points: Points,
    *,
    passes: int = 2,
    max_turn: float = 60.0,
) -> Int[np.ndarray, "T 3"]:
    """Faces int32 [T, 3] of the mesh (`vertices` [M, 3], `faces` [T, 3]) with edges flipped to
    lower the squared distance of the cloud `points` [N, 3] to the surface (see the module).

    passes: rounds of measure-and-flip, ≥ 0, e.g. 2 (a third gains under 1 %; a pass that
    flips nothing ends the work).
    max_turn: largest angle in degrees between a new face's normal and the old pair's, in
    (0, 180), e.g. 60. The vertices, orientation, boundary and the edge count stay as they are;
    a manifold mesh stays manifold.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.array(faces, dtype=np.int64).reshape(-1, 3)
    x = np.asarray(points, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must be [M, 3], got shape {v.shape}")
    if x.ndim != 2 or x.shape[1] != 3 or len(x) == 0:
        raise ValueError(f"points must be [N >= 1, 3], got shape {x.shape}")
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces must index [0, {len(v)}), got range {f.min()}..{f.max()}")
    if passes < 0:
        raise ValueError(f"passes must be >= 0, got {passes}")
    if not 0.0 < max_turn < 180.0:
        raise ValueError(f"max_turn must be in (0, 180) degrees, got {max_turn}")
    # Imported on first use: `import jaxsimp` does not pay numba's import.
    from ._flip_kernel import apply_flips, flip_gains

    m = len(v)
    region = scipy.spatial.cKDTree(v).query(x, workers=-1)[1]
    members = np.argsort(region, kind="stable")
    start = np.searchsorted(region[members], np.arange(m + 1))
    min_cos = float(np.cos(np.radians(max_turn)))
    noise = 1e-12 * float(np.sum((x.max(axis=0) - x.min(axis=0)) ** 2))
    touched = np.ones(len(f), bool)
    last_keys, last_gains = np.zeros(0, np.int64), np.zeros(0)
    for _ in range(passes):
        quads, face_pair = _interior_quads(f, m)
        if len(quads) == 0:
            break
        keys = edge_keys(quads[:, :2], m)
        # An edge whose two faces no flip rewrote has the same quad and points: its gain stands.
        todo = touched[face_pair].any(axis=1)
        gains = np.empty(len(quads))
        gains[~todo] = last_gains[np.searchsorted(last_keys, keys[~todo])]
        gains[todo] = flip_gains(v, quads[todo], x, start, members)
        # Where both diagonals fit the points equally (a planar quad) the gain is rounding noise.
        gains[gains <= noise] = 0.0
        order = np.argsort(-gains, kind="stable")
        existing = unique_keys(edge_keys(np.sort(half_edges(f), axis=1), m))
        touched = apply_flips(v, f, quads, face_pair, gains, order, existing, min_cos)
        if not touched.any():
            break
        sort = np.argsort(keys)
        last_keys, last_gains = keys[sort], gains[sort]
    return f.astype(np.int32)


def _interior_quads(f: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(a, b, c, d) and (face of a→b, face of b→a) for every edge with a face on each side:
    faces (a, b, c) and (b, a, d)."""
    he = half_edges(f)
    tail, head, far = he[:, 0], he[:, 1], np.roll(f, -2, axis=1).reshape(-1)
    owner = np.repeat(np.arange(len(f)), 3)
    key, twin_key = edge_keys(he, m), edge_keys(he[:, ::-1], m)
    order = np.argsort(key)
    at = np.clip(np.searchsorted(key, twin_key, sorter=order), 0, len(key) - 1)
    twin = order[at]
    ok = (key[twin] == twin_key) & (tail < head)
    h, g = np.flatnonzero(ok), twin[ok]
    quads = np.stack([tail[h], head[h], far[h], far[g]], 1)
    return quads, np.stack([owner[h], owner[g]], 1)
