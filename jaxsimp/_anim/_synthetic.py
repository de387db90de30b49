"""Procedural test animation: a skinned tube that bends, twists, translates and scales.

Used by the demo and the test suite so that neither needs downloaded data.
"""

from __future__ import annotations

import numpy as np


def _tube(rings: int, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Rest shape: a closed-side tube of height 2 along z, radius 0.25, and its triangles."""
    z = np.linspace(-1.0, 1.0, rings)
    phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    rest = np.stack([0.25 * np.cos(pp), 0.25 * np.sin(pp), zz], axis=-1).reshape(-1, 3)
    r, s = np.meshgrid(np.arange(rings - 1), np.arange(segments), indexing="ij")
    a = r * segments + s
    b = r * segments + (s + 1) % segments
    c = a + segments
    d = b + segments
    faces = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
    return rest, faces.astype(np.int32)


def _rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation matrices [..., 3, 3] for unit `axis` and angles [...]."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.asarray(angle)[..., None, None]
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * (k @ k)


def procedural_animation(
    *,
    n_frames: int = 60,
    rings: int = 24,
    segments: int = 16,
    rigid_motion: bool = True,
    shear: float = 0.0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """A two-bone skinned tube animation with optional global similarity motion and shear.

    Args:
        n_frames: number of frames F, e.g. 60 (≥ 1).
        rings, segments: tube resolution; V = rings · segments, e.g. 24 · 16 = 384.
        rigid_motion: add a time-varying rotation, translation and uniform scale.
        shear: amplitude of a time-varying xy shear (0 for none), e.g. 0.2.
        seed: seed of the small per-vertex wobble that keeps the data full rank.

    Returns:
        (frames float32 [F, V, 3], faces int32 [T, 3]).
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    if rings < 2 or segments < 3:
        raise ValueError(f"rings must be >= 2 and segments >= 3, got {rings}, {segments}")
    rest, faces = _tube(rings, segments)
    t = np.linspace(0.0, 1.0, n_frames)
    # Linear-blend weights of the upper bone: a smooth step around the joint at z = 0.
    w = 1.0 / (1.0 + np.exp(-rest[:, 2] / 0.15))
    bend = _rotation(np.array([0.0, 1.0, 0.0]), 1.2 * np.sin(2 * np.pi * t))  # [F, 3, 3]
    upper = np.einsum("fij,vj->fvi", bend, rest)
    skinned = (1 - w)[None, :, None] * rest[None] + w[None, :, None] * upper
    rng = np.random.default_rng(seed)
    wobble = 0.01 * rng.standard_normal((3, rest.shape[0], 3))
    phases = np.stack([np.sin(2 * np.pi * (k + 1) * t) for k in range(3)], -1)  # [F, 3]
    frames = skinned + np.einsum("fk,kvi->fvi", phases, wobble)
    if rigid_motion:
        spin = _rotation(np.array([0.0, 0.0, 1.0]), 0.8 * t)
        scale = 1.0 + 0.3 * t
        move = np.stack([2.0 * t, np.sin(np.pi * t), 0.5 * t], -1)
        frames = scale[:, None, None] * np.einsum("fij,fvj->fvi", spin, frames) + move[:, None]
    if shear:
        s = np.zeros((n_frames, 3, 3)) + np.eye(3)
        s[:, 0, 1] = shear * np.sin(np.pi * t)
        s[:, 1, 0] = 0.5 * shear * t
        frames = np.einsum("fij,fvj->fvi", s, frames)
    return frames.astype(np.float32), faces
