"""Procedural point cloud: a torus sampled uniformly by area, with its analytic normals and a
fine triangulation of the same surface to measure reconstructions against.

Used by `jaxsimp demo` and the test suite, so that neither needs downloaded data.

The torus p(u, v) = ((R + r cos v) cos u, (R + r cos v) sin u, r sin v) has the area element
r (R + r cos v) du dv, so v is drawn by rejection against (R + r cos v) / (R + r). Its Gaussian
curvature changes sign between the outer (elliptic) and inner (hyperbolic) rings, which gives
the DSO and the reconstruction something to follow.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from jaxtyping import Float, Int

MAJOR_RADIUS = 1.0  # R: centre of the tube to the centre of the torus
MINOR_RADIUS = 0.35  # r: radius of the tube


class ProceduralPoints(NamedTuple):
    """`points` float32 [N, 3] on the torus, their outward unit `normals` float32 [N, 3], and
    the reference surface: `vertices` float64 [V, 3] on the torus and `faces` int32 [T, 3]
    (counter-clockwise seen from outside)."""

    points: Float[np.ndarray, "N 3"]
    normals: Float[np.ndarray, "N 3"]
    vertices: Float[np.ndarray, "V 3"]
    faces: Int[np.ndarray, "T 3"]


def _torus(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions and outward unit normals at parameters u, v (radians, same shape)."""
    normals = np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], axis=-1)
    centres = MAJOR_RADIUS * np.stack([np.cos(u), np.sin(u), np.zeros_like(u)], axis=-1)
    return centres + MINOR_RADIUS * normals, normals


def _grid(around: int, across: int) -> tuple[np.ndarray, np.ndarray]:
    """The torus triangulated on an around × across parameter grid (u: around the hole)."""
    u, v = np.meshgrid(
        np.linspace(0.0, 2.0 * np.pi, around, endpoint=False),
        np.linspace(0.0, 2.0 * np.pi, across, endpoint=False),
        indexing="ij",
    )
    vertices = _torus(u, v)[0].reshape(-1, 3)
    i, j = np.meshgrid(np.arange(around), np.arange(across), indexing="ij")
    a = i * across + j
    b = (i + 1) % around * across + j  # next in u
    c = i * across + (j + 1) % across  # next in v
    d = (i + 1) % around * across + (j + 1) % across
    # ∂p/∂u × ∂p/∂v points outwards: (a, b, d) and (a, d, c) are counter-clockwise from outside.
    faces = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
    return vertices, faces.astype(np.int32)


def procedural_points(
    n: int, *, seed: int = 0, around: int = 256, across: int = 96
) -> ProceduralPoints:
    """`n` points drawn uniformly by area on a torus (R = 1, r = 0.35), and its triangulation.

    Args:
        n: number of points N, e.g. 20_000 (≥ 1).
        seed: random seed; the same (n, seed) gives the same points.
        around, across: reference grid, e.g. 256 × 96 (49,152 triangles, within 7.5e-5 of the
            bounding-box diagonal of the analytic surface); each ≥ 3.

    Returns:
        ProceduralPoints(points, normals, vertices, faces).
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if around < 3 or across < 3:
        raise ValueError(f"around and across must be >= 3, got {around}, {across}")
    rng = np.random.default_rng(seed)
    u, v = np.empty(0), np.empty(0)
    while len(v) < n:
        # About 74 % of the candidates are kept (R / (R + r)); draw enough for most of the rest.
        m = 2 * (n - len(v)) + 16
        cu, cv, w = rng.uniform(0.0, 2.0 * np.pi, (3, m))
        w = w / (2.0 * np.pi) * (MAJOR_RADIUS + MINOR_RADIUS)
        keep = w <= MAJOR_RADIUS + MINOR_RADIUS * np.cos(cv)
        u, v = np.concatenate([u, cu[keep]]), np.concatenate([v, cv[keep]])
    points, normals = _torus(u[:n], v[:n])
    vertices, faces = _grid(around, across)
    return ProceduralPoints(points.astype(np.float32), normals.astype(np.float32), vertices, faces)
