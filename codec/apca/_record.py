"""The decoded content of a .apca file: a frozen record of dequantised NumPy arrays.

A record describes the animation P_t = A_t (M + sum_i c_{t,i} B_i) per axis:
for axis a in (x, y, z), Y_t[:, a] = mean[:, a] + coeffs[a][t] @ bases[a], and the frame is
X_t = Y_t @ affine[t, :3, :3].T + affine[t, :3, 3].

A skinned record (`Record.skin`, format 1.4) puts linear blend skinning between the two:
S_t(v) = sum_k w_{v,k} (R(q_{t,b}) Y_t(v) + tau_{t,b}) with b = indices[v, k], and
X_t = A_t S_t; the mean is then the rest pose and the bases are corrective shapes in rest space,
applied before skinning as UsdSkel blend shapes and glTF morph targets are.

A `Record` is a JAX pytree once JAX is loaded (registered by `register_pytree`, which
`apca.jax_frames`' module calls, and at import of this module when JAX is already imported):
`mean`, `bases`, `coeffs` and `affine` are its leaves; `faces`, `fps`, `metadata` and `params`
are static (a skin adds its weights, rotations and translations as leaves; its indices, parents
and pivots are static). So `jax.jit(apca.jax_frames)(record)` works, and `jax.vmap` over records
whose leaves are stacked along a new first axis (equal shapes and equal static fields) decodes a
batch. Importing this module never imports JAX.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import numpy as np

AXES = ("x", "y", "z")


@dataclasses.dataclass(frozen=True, eq=False)
class Skin:
    """Linear blend skinning of a record's shapes by B bones with K influences per vertex.

    Attributes:
        indices: int32 [V, K], the bone of each influence (0 <= index < B).
        weights: float64 [V, K], non-negative, each row summing to 1 (unused slots weigh 0).
        rotations: float64 [F, B, 4], per frame and bone a quaternion (w, x, y, z); its rotation
            is `quaternion_matrices`' (a non-unit quaternion is normalised, zero gives I).
        translations: float64 [F, B, 3], per frame and bone the translation tau.
        parents: int32 [B], a joint hierarchy (format 1.5): each bone's parent (-1 a root,
            parents before children), or None (independent bones). Informative for the record's
            frames (rotations and translations are the composed world values); writers author
            the skeleton as that tree.
        pivots: float64 [B, 3], each bone's pivot (its joint's position in the rest pose: bone
            b maps it to R c + tau), or None.

    Vertex v of frame t is S_t(v) = sum_k weights[v, k] (R_{t,b} Y_t(v) + tau_{t,b}),
    b = indices[v, k], where Y_t is the record's per-axis PCA shape of frame t.
    """

    indices: np.ndarray
    weights: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    parents: np.ndarray | None = None
    pivots: np.ndarray | None = None

    def __post_init__(self):
        idx, w = np.shape(self.indices), np.shape(self.weights)
        rot, tr = np.shape(self.rotations), np.shape(self.translations)
        if len(idx) != 2 or idx != w:
            raise ValueError(f"Skin indices {idx} and weights {w} must both be [V, K]")
        if len(rot) != 3 or rot[2] != 4:
            raise ValueError(f"Skin rotations must be [F, B, 4] quaternions, got shape {rot}")
        if tr != rot[:2] + (3,):
            raise ValueError(f"Skin translations must be [F, B, 3] = {rot[:2] + (3,)}, got {tr}")
        if not np.issubdtype(np.asarray(self.indices).dtype, np.integer):
            raise TypeError(f"Skin indices must be integers, got {np.asarray(self.indices).dtype}")
        if (
            idx[0]
            and idx[1]
            and not 0 <= int(np.min(self.indices)) <= int(np.max(self.indices)) < max(rot[1], 1)
        ):
            raise ValueError(f"Skin indices must lie in [0, {rot[1]}) (B bones)")
        if self.parents is not None:
            par = np.asarray(self.parents)
            if par.shape != (rot[1],) or not np.issubdtype(par.dtype, np.integer):
                raise ValueError(f"Skin parents must be B = {rot[1]} integers, got {par.shape}")
            bad = np.flatnonzero((par < -1) | (par >= np.arange(rot[1])))
            if len(bad):
                raise ValueError(
                    f"Skin parents: bone {bad[0]}'s parent {par[bad[0]]} must lie in "
                    f"[-1, {bad[0] - 1}] (parents before children)"
                )
        if self.pivots is not None and np.shape(self.pivots) != (rot[1], 3):
            raise ValueError(
                f"Skin pivots must be [B, 3] = {(rot[1], 3)}, got {np.shape(self.pivots)}"
            )

    @property
    def n_bones(self) -> int:
        return int(np.shape(self.rotations)[1])

    @property
    def influences(self) -> int:
        return int(np.shape(self.indices)[1])


def quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """Rotation matrices [..., 3, 3] of quaternions [..., 4] (w, x, y, z), float64.

    R = I + s [[-(y²+z²), xy−wz, xz+wy], [xy+wz, −(x²+z²), yz−wx], [xz−wy, yz+wx, −(x²+y²)]]
    with s = 2 / |q|² (s = 0 for q = 0): a rotation for any non-zero q, whatever its norm.
    """
    q = np.asarray(q, np.float64)
    w, x, y, z = np.moveaxis(q, -1, 0)
    n = w * w + x * x + y * y + z * z
    s = np.divide(2.0, n, out=np.zeros_like(n), where=n > 0)
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - s * (y * y + z * z)
    out[..., 0, 1] = s * (x * y - w * z)
    out[..., 0, 2] = s * (x * z + w * y)
    out[..., 1, 0] = s * (x * y + w * z)
    out[..., 1, 1] = 1 - s * (x * x + z * z)
    out[..., 1, 2] = s * (y * z - w * x)
    out[..., 2, 0] = s * (x * z - w * y)
    out[..., 2, 1] = s * (y * z + w * x)
    out[..., 2, 2] = 1 - s * (x * x + y * y)
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class Record:
    """Dequantised parameters of one compressed animation.

    Attributes:
        mean: float64 [V, 3], the mean normalised shape M (same units as the input).
        bases: per axis a float64 [k_a, V] array; row i is basis B_{a,i} (k_a may be 0).
        coeffs: per axis a float64 [F, k_a] array; c_{t,a,i} weighs B_{a,i} in frame t.
        affine: float64 [F, 4, 4], per-frame affine A_t (column vectors, last row 0 0 0 1).
        faces: int32 [T, 3] triangle indices into the V vertices, or None.
        fps: frames per second of playback, e.g. 24.0.
        metadata: user metadata (str keys; msgpack-representable values).
        params: the encoder's parameters as stored in the file (informative).
        skin: linear blend skinning between the PCA shapes and the affine track, or None.
    """

    mean: np.ndarray
    bases: tuple[np.ndarray, np.ndarray, np.ndarray]
    coeffs: tuple[np.ndarray, np.ndarray, np.ndarray]
    affine: np.ndarray
    faces: np.ndarray | None = None
    fps: float = 24.0
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    params: dict[str, Any] = dataclasses.field(default_factory=dict)
    skin: Skin | None = None

    @property
    def n_frames(self) -> int:
        return int(self.affine.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.mean.shape[0])

    @property
    def n_bases(self) -> tuple[int, int, int]:
        return tuple(int(b.shape[0]) for b in self.bases)  # type: ignore[return-value]


def matrix_quaternions(rotations) -> np.ndarray:
    """Unit quaternions [..., 4] (w, x, y, z) of rotation matrices [..., 3, 3], the inverse of
    `quaternion_matrices` (Shepperd, "Quaternion from rotation matrix", J. Guidance and Control
    1(3), 1978: the largest of the four squared components is the divisor, so no branch loses
    precision); quaternions [..., 4] pass through."""
    r = np.asarray(rotations, np.float64)
    if r.shape[-1] == 4:
        return r.copy()
    tr = np.trace(r, axis1=-2, axis2=-1)
    d = np.stack([tr, r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]], -1)
    pick = np.argmax(d, -1)
    out = np.empty(r.shape[:-2] + (4,))
    m = r
    cases = [
        (
            1 + tr,
            m[..., 2, 1] - m[..., 1, 2],
            m[..., 0, 2] - m[..., 2, 0],
            m[..., 1, 0] - m[..., 0, 1],
        ),
        (
            m[..., 2, 1] - m[..., 1, 2],
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            m[..., 0, 1] + m[..., 1, 0],
            m[..., 0, 2] + m[..., 2, 0],
        ),
        (
            m[..., 0, 2] - m[..., 2, 0],
            m[..., 0, 1] + m[..., 1, 0],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            m[..., 1, 2] + m[..., 2, 1],
        ),
        (
            m[..., 1, 0] - m[..., 0, 1],
            m[..., 0, 2] + m[..., 2, 0],
            m[..., 1, 2] + m[..., 2, 1],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ),
    ]
    for c, comps in enumerate(cases):
        sel = pick == c
        q = np.stack(comps, -1)[sel]
        out[sel] = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return out


def continuous_hemisphere(q: np.ndarray) -> np.ndarray:
    """Quaternions [F, ..., 4] with each frame's sign chosen to agree with the previous frame's
    (q and −q are the same rotation; interpolation between keys should not take the long way)."""
    q = np.array(q, dtype=np.float64)
    for t in range(1, len(q)):
        flip = np.sum(q[t] * q[t - 1], axis=-1) < 0
        q[t][flip] *= -1.0
    return q


_LEAVES = ("mean", "bases", "coeffs", "affine")
_SKIN_LEAVES = ("weights", "rotations", "translations")


class _Static:
    """The static fields of a flattened Record: equal when faces, fps, metadata, params and the
    skin's indices are equal (JAX compares treedefs to reuse a compiled function), hashed
    cheaply."""

    __slots__ = ("faces", "fps", "metadata", "params", "indices", "parents", "pivots")

    def __init__(self, record: Record):
        self.faces, self.fps = record.faces, record.fps
        self.metadata, self.params = record.metadata, record.params
        skin = record.skin
        self.indices = None if skin is None else skin.indices
        self.parents = None if skin is None else skin.parents
        self.pivots = None if skin is None else skin.pivots

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, _Static):
            return NotImplemented
        return (
            _same_array(self.faces, other.faces)
            and _same_array(self.indices, other.indices)
            and _same_array(self.parents, other.parents)
            and _same_array(self.pivots, other.pivots)
            and self.fps == other.fps
            and self.metadata == other.metadata
            and self.params == other.params
        )

    def __hash__(self) -> int:
        shape = None if self.faces is None else tuple(np.shape(self.faces))
        skin = None if self.indices is None else tuple(np.shape(self.indices))
        return hash((shape, skin, self.fps))


def _same_array(a, b) -> bool:
    if (a is None) != (b is None):
        return False
    return a is None or a is b or np.array_equal(a, b)


def _flatten(record: Record):
    leaves = tuple(getattr(record, f) for f in _LEAVES)
    if record.skin is not None:
        leaves += (tuple(getattr(record.skin, f) for f in _SKIN_LEAVES),)
    return leaves, _Static(record)


def _unflatten(static: _Static, leaves) -> Record:
    # Not through __init__: under a transformation the leaves are tracers (or placeholders),
    # not the NumPy arrays the annotations describe.
    record = object.__new__(Record)
    mean, bases, coeffs, affine = leaves[:4]
    skin = None
    if static.indices is not None:
        skin = object.__new__(Skin)
        object.__setattr__(skin, "indices", static.indices)
        object.__setattr__(skin, "parents", static.parents)
        object.__setattr__(skin, "pivots", static.pivots)
        for name, value in zip(_SKIN_LEAVES, leaves[4]):
            object.__setattr__(skin, name, value)
    values = dict(mean=mean, bases=tuple(bases), coeffs=tuple(coeffs), affine=affine)
    values.update(faces=static.faces, fps=static.fps, metadata=static.metadata, skin=skin)
    for name, value in dict(values, params=static.params).items():
        object.__setattr__(record, name, value)
    return record


_registered = False


def register_pytree() -> None:
    """Register `Record` as a JAX pytree (idempotent; imports JAX)."""
    global _registered
    if _registered:
        return
    import jax

    jax.tree_util.register_pytree_node(Record, _flatten, _unflatten)
    _registered = True


if "jax" in sys.modules:
    register_pytree()
