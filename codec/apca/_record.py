"""The decoded content of a .apca file: a frozen record of dequantised NumPy arrays.

A record describes the animation P_t = A_t (M + sum_i c_{t,i} B_i) per axis:
for axis a in (x, y, z), Y_t[:, a] = mean[:, a] + coeffs[a][t] @ bases[a], and the frame is
X_t = Y_t @ affine[t, :3, :3].T + affine[t, :3, 3].

A `Record` is a JAX pytree once JAX is loaded (registered by `register_pytree`, which
`apca.jax_frames`' module calls, and at import of this module when JAX is already imported):
`mean`, `bases`, `coeffs` and `affine` are its leaves; `faces`, `fps`, `metadata` and `params`
are static. So `jax.jit(apca.jax_frames)(record)` works, and `jax.vmap` over records whose
leaves are stacked along a new first axis (equal shapes and equal static fields) decodes a
batch. Importing this module never imports JAX.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import numpy as np

AXES = ("x", "y", "z")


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
    """

    mean: np.ndarray
    bases: tuple[np.ndarray, np.ndarray, np.ndarray]
    coeffs: tuple[np.ndarray, np.ndarray, np.ndarray]
    affine: np.ndarray
    faces: np.ndarray | None = None
    fps: float = 24.0
    metadata: dict[str, Any] = dataclasses.field(default_factory=dict)
    params: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.affine.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.mean.shape[0])

    @property
    def n_bases(self) -> tuple[int, int, int]:
        return tuple(int(b.shape[0]) for b in self.bases)  # type: ignore[return-value]


_LEAVES = ("mean", "bases", "coeffs", "affine")


class _Static:
    """The static fields of a flattened Record: equal when faces, fps, metadata and params
    are equal (JAX compares treedefs to reuse a compiled function), hashed cheaply."""

    __slots__ = ("faces", "fps", "metadata", "params")

    def __init__(self, record: Record):
        self.faces, self.fps = record.faces, record.fps
        self.metadata, self.params = record.metadata, record.params

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, _Static):
            return NotImplemented
        if (self.faces is None) != (other.faces is None):
            return False
        same_faces = self.faces is None or (
            self.faces is other.faces or np.array_equal(self.faces, other.faces)
        )
        return (
            same_faces
            and self.fps == other.fps
            and self.metadata == other.metadata
            and self.params == other.params
        )

    def __hash__(self) -> int:
        shape = None if self.faces is None else tuple(np.shape(self.faces))
        return hash((shape, self.fps))


def _flatten(record: Record):
    return tuple(getattr(record, f) for f in _LEAVES), _Static(record)


def _unflatten(static: _Static, leaves) -> Record:
    # Not through __init__: under a transformation the leaves are tracers (or placeholders),
    # not the NumPy arrays the annotations describe.
    record = object.__new__(Record)
    mean, bases, coeffs, affine = leaves
    values = dict(mean=mean, bases=tuple(bases), coeffs=tuple(coeffs), affine=affine)
    values.update(faces=static.faces, fps=static.fps, metadata=static.metadata)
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
