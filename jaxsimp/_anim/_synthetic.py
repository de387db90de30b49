"""Procedural test animation: a skinned tube that bends, twists, translates and scales.

Used by the demo and the test suite so that neither needs downloaded data.
"""

from __future__ import annotations

from typing import NamedTuple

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


class SkinnedCharacter(NamedTuple):
    """A procedural character baked with linear blend skinning, and its ground truth.

    Frame t, vertex v: frames[t, v] = Σ_k weights[v, k] (rotations[t, b] @ rest[v] +
    translations[t, b]) with b = indices[v, k] (skinning transforms: bind pose to frame t).
    """

    frames: np.ndarray  # float32 [F, V, 3]
    faces: np.ndarray  # int32 [T, 3]
    rest: np.ndarray  # float32 [V, 3], the bind (T-)pose
    indices: np.ndarray  # int32 [V, K], joints influencing each vertex
    weights: np.ndarray  # float32 [V, K], ≥ 0, rows sum to 1
    rotations: np.ndarray  # float32 [F, B, 3, 3], world rotation of each joint
    translations: np.ndarray  # float32 [F, B, 3]
    parents: np.ndarray  # int32 [B], parent joint (-1 for the root), parent before child
    joints: np.ndarray  # float32 [B, 3], joint positions in the bind pose
    names: tuple[str, ...]  # joint names


# Bind pose (y up, facing +z, T-pose, ~1.9 units tall): name, parent, head, tail, radius.
# Ordered so that any prefix is a connected skeleton (parent before child).
_SKELETON = (
    ("pelvis", -1, (0.0, 1.0, 0.0), (0.0, 1.1, 0.0), 0.15),
    ("spine1", 0, (0.0, 1.1, 0.0), (0.0, 1.25, 0.0), 0.14),
    ("spine2", 1, (0.0, 1.25, 0.0), (0.0, 1.4, 0.0), 0.15),
    ("chest", 2, (0.0, 1.4, 0.0), (0.0, 1.55, 0.0), 0.17),
    ("neck", 3, (0.0, 1.55, 0.0), (0.0, 1.65, 0.0), 0.06),
    ("head", 4, (0.0, 1.65, 0.0), (0.0, 1.9, 0.02), 0.11),
    ("thigh_l", 0, (0.1, 1.0, 0.0), (0.1, 0.55, 0.0), 0.08),
    ("thigh_r", 0, (-0.1, 1.0, 0.0), (-0.1, 0.55, 0.0), 0.08),
    ("shin_l", 6, (0.1, 0.55, 0.0), (0.1, 0.1, 0.0), 0.06),
    ("shin_r", 7, (-0.1, 0.55, 0.0), (-0.1, 0.1, 0.0), 0.06),
    ("clavicle_l", 3, (0.05, 1.5, 0.0), (0.2, 1.52, 0.0), 0.05),
    ("clavicle_r", 3, (-0.05, 1.5, 0.0), (-0.2, 1.52, 0.0), 0.05),
    ("upperarm_l", 10, (0.2, 1.52, 0.0), (0.48, 1.52, 0.0), 0.05),
    ("upperarm_r", 11, (-0.2, 1.52, 0.0), (-0.48, 1.52, 0.0), 0.05),
    ("forearm_l", 12, (0.48, 1.52, 0.0), (0.74, 1.52, 0.0), 0.045),
    ("forearm_r", 13, (-0.48, 1.52, 0.0), (-0.74, 1.52, 0.0), 0.045),
    ("foot_l", 8, (0.1, 0.1, 0.0), (0.1, 0.03, 0.18), 0.045),
    ("foot_r", 9, (-0.1, 0.1, 0.0), (-0.1, 0.03, 0.18), 0.045),
    ("hand_l", 14, (0.74, 1.52, 0.0), (0.86, 1.52, 0.0), 0.04),
    ("hand_r", 15, (-0.74, 1.52, 0.0), (-0.86, 1.52, 0.0), 0.04),
)

# Walk cycle: per joint the local rotation axis and amplitude (radians) of a sine at the
# cycle's phase plus a joint offset (half a cycle between left and right).
_SWING = {
    "pelvis": ((0.0, 1.0, 0.0), 0.15, 0.0),
    "spine1": ((1.0, 0.0, 0.0), 0.08, 0.25),
    "spine2": ((0.0, 1.0, 0.0), 0.12, 0.5),
    "chest": ((0.0, 0.0, 1.0), 0.08, 0.0),
    "neck": ((1.0, 0.0, 0.0), 0.15, 0.1),
    "head": ((0.0, 1.0, 0.0), 0.35, 0.3),
    "thigh_l": ((1.0, 0.0, 0.0), 0.6, 0.0),
    "thigh_r": ((1.0, 0.0, 0.0), 0.6, 0.5),
    "shin_l": ((1.0, 0.0, 0.0), 0.5, 0.2),
    "shin_r": ((1.0, 0.0, 0.0), 0.5, 0.7),
    "clavicle_l": ((0.0, 0.0, 1.0), 0.12, 0.0),
    "clavicle_r": ((0.0, 0.0, 1.0), 0.12, 0.5),
    "upperarm_l": ((0.0, 1.0, 0.0), 0.5, 0.5),
    "upperarm_r": ((0.0, 1.0, 0.0), 0.5, 0.0),
    "forearm_l": ((0.0, 1.0, 0.0), 0.4, 0.6),
    "forearm_r": ((0.0, 1.0, 0.0), 0.4, 0.1),
    "foot_l": ((1.0, 0.0, 0.0), 0.3, 0.4),
    "foot_r": ((1.0, 0.0, 0.0), 0.3, 0.9),
    "hand_l": ((0.0, 0.0, 1.0), 0.4, 0.3),
    "hand_r": ((0.0, 0.0, 1.0), 0.4, 0.8),
}


def _skeleton(n_joints: int) -> list[tuple]:
    """The first `n_joints` joints of the biped; beyond 20, a tail chain behind the pelvis."""
    joints = list(_SKELETON[:n_joints])
    parent, head = 0, np.array([0.0, 1.0, -0.1])
    for i in range(n_joints - len(_SKELETON)):
        tail = head + np.array([0.0, -0.03, -0.12])
        joints.append((f"tail{i}", parent, tuple(head), tuple(tail), max(0.05 - 0.003 * i, 0.02)))
        parent, head = len(joints) - 1, tail
    return joints


def _bone_tube(head: np.ndarray, tail: np.ndarray, radius: float, rings: int, segments: int):
    """A low-poly tube from `head` to `tail` with capped ends: points and local triangles."""
    axis = tail - head
    direction = axis / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(direction[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u)
    w = np.cross(direction, u)
    phi = 2.0 * np.pi * np.arange(segments) / segments
    s = np.linspace(0.0, 1.0, rings)
    # Rings narrow a little towards the ends, as a game mesh's limbs do.
    r = radius * (1.0 - 0.25 * (2.0 * s - 1.0) ** 2)
    points = (
        head[None, None]
        + s[:, None, None] * axis[None, None]
        + r[:, None, None] * (np.cos(phi)[None, :, None] * u + np.sin(phi)[None, :, None] * w)
    ).reshape(-1, 3)
    ring, seg = np.meshgrid(np.arange(rings - 1), np.arange(segments), indexing="ij")
    a = ring * segments + seg
    b = ring * segments + (seg + 1) % segments
    c, d = a + segments, b + segments
    sides = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
    fan = np.arange(1, segments - 1)
    first = np.stack([np.zeros_like(fan), fan + 1, fan], -1)
    last = (rings - 1) * segments + np.stack([np.zeros_like(fan), fan, fan + 1], -1)
    return points, np.concatenate([sides, first, last])


def _segment_distances(points: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """Distances [V, B] from each point to each bone segment."""
    axis = tails - heads
    s = np.einsum("vbi,bi->vb", points[:, None] - heads[None], axis) / np.sum(axis * axis, -1)
    closest = heads[None] + np.clip(s, 0.0, 1.0)[..., None] * axis[None]
    return np.linalg.norm(points[:, None] - closest, axis=-1)


def skinned_character(
    *,
    n_frames: int = 60,
    n_joints: int = 20,
    n_vertices: int = 400,
    influences: int = 4,
    seed: int = 0,
) -> SkinnedCharacter:
    """A low-poly game-style biped walking one cycle, baked with linear blend skinning.

    The skeleton is a biped (pelvis, spine, neck, head, arms, legs: 20 joints; fewer keep a
    prefix of it, more add a tail chain); the mesh is one capped pentagonal tube per bone;
    weights fall off with the distance to each bone (normalised by its radius), keeping the
    `influences` largest; each joint swings about one local axis in a walk cycle with seeded
    phase and amplitude jitter, and the root walks forward and bobs.

    Args:
        n_frames: number of frames F, e.g. 60 (≥ 1).
        n_joints: number of joints B, e.g. 20 (≥ 1).
        n_vertices: approximate vertex count V, e.g. 400 (≥ 10 per joint is used).
        influences: joints per vertex K, e.g. 4 (1 to 8, at most `n_joints`).
        seed: seed of the phase and amplitude jitter.

    Returns:
        A `SkinnedCharacter`: frames float32 [F, V, 3], faces int32 [T, 3] and the ground
        truth (rest, indices, weights, per-frame joint rotations and translations, parents).
    """
    if n_frames < 1:
        raise ValueError(f"n_frames must be >= 1, got {n_frames}")
    if n_joints < 1:
        raise ValueError(f"n_joints must be >= 1, got {n_joints}")
    if not 1 <= influences <= min(8, n_joints):
        raise ValueError(f"influences must be in 1..{min(8, n_joints)}, got {influences}")
    if n_vertices < 1:
        raise ValueError(f"n_vertices must be >= 1, got {n_vertices}")
    segments = 5
    rings = max(2, round(n_vertices / (n_joints * segments)))
    skeleton = _skeleton(n_joints)
    names = tuple(j[0] for j in skeleton)
    parents = np.array([j[1] for j in skeleton], np.int32)
    heads = np.array([j[2] for j in skeleton])
    tails = np.array([j[3] for j in skeleton])
    pieces, faces, offset = [], [], 0
    for _, _, head, tail, radius in skeleton:
        points, triangles = _bone_tube(np.array(head), np.array(tail), radius, rings, segments)
        pieces.append(points)
        faces.append(triangles + offset)
        offset += len(points)
    rest = np.concatenate(pieces)
    radii = np.array([j[4] for j in skeleton])
    closeness = (radii[None] / np.maximum(_segment_distances(rest, heads, tails), 1e-6)) ** 4
    indices = np.argsort(-closeness, axis=1, kind="stable")[:, :influences]
    weights = np.take_along_axis(closeness, indices, axis=1)
    weights /= weights.sum(1, keepdims=True)

    rng = np.random.default_rng(seed)
    phase = 2.0 * np.pi * np.linspace(0.0, 1.0, n_frames, endpoint=False)
    local = np.zeros((n_frames, n_joints, 3, 3))
    for j, name in enumerate(names):
        axis, amplitude, shift = _SWING.get(name, ((0.0, 1.0, 0.0), 0.3, 0.1 * j))
        jitter_axis = np.array(axis) + 0.15 * rng.standard_normal(3)
        jitter_axis /= np.linalg.norm(jitter_axis)
        angle = (
            amplitude
            * (1.0 + 0.2 * rng.standard_normal())
            * np.sin(phase + 2.0 * np.pi * (shift + 0.05 * rng.standard_normal()))
        )
        local[:, j] = _rotation(jitter_axis, angle)
    move = np.stack(
        [0.05 * np.sin(phase), 0.04 * np.cos(2.0 * phase), 1.2 * phase / (2.0 * np.pi)], -1
    )
    rotations = np.zeros_like(local)
    positions = np.zeros((n_frames, n_joints, 3))
    for j in range(n_joints):
        p = parents[j]
        if p < 0:
            rotations[:, j] = local[:, j]
            positions[:, j] = heads[j] + move
        else:
            rotations[:, j] = rotations[:, p] @ local[:, j]
            positions[:, j] = positions[:, p] + rotations[:, p] @ (heads[j] - heads[p])
    translations = positions - np.einsum("fbij,bj->fbi", rotations, heads)
    rest32, weights32 = rest.astype(np.float32), weights.astype(np.float32)
    rotations32, translations32 = rotations.astype(np.float32), translations.astype(np.float32)
    moved = np.einsum("fbij,vj->fvbi", rotations, rest) + translations[:, None]  # [F, V, B, 3]
    picked = np.take_along_axis(moved, indices[None, :, :, None], axis=2)
    frames = np.einsum("vk,fvki->fvi", weights, picked)
    return SkinnedCharacter(
        frames=frames.astype(np.float32),
        faces=np.concatenate(faces).astype(np.int32),
        rest=rest32,
        indices=indices.astype(np.int32),
        weights=weights32,
        rotations=rotations32,
        translations=translations32,
        parents=parents,
        joints=heads.astype(np.float32),
        names=names,
    )
