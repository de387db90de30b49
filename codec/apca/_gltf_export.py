"""Decoded .apca records as glTF 2.0 assets (Khronos, "glTF 2.0 Specification", 2021): a mesh
with morph targets, and for a skinned record a skin of animated joints.

The record's animation X_t = A_t Σ_k w (R Y_t + τ), Y_t = M + Σ_i c_{t,i} e_a B_{a,i}, maps onto
glTF's vertex pipeline (§3.7.2.2 morph targets, then §3.7.3 skinning):
- POSITION is the rest shape M' and each corrective basis with a varying coefficient is one morph
  target (a VEC3 target whose one non-zero component is e_a B'_i), weighted by an animated
  `weights` channel. The coefficient ranges are folded as for USD (`_assets.fold_ranges`), so
  every weight lies in [0, 1] where DCC sliders expect it.
- a skin's B bones are joint nodes bound at their vertices' centroids c_j (inverseBindMatrices =
  translation by −c_j) with translation R c_j + τ and rotation q per frame (under a hierarchy,
  format 1.5, each joint its parent's child with the local TRS); JOINTS_n / WEIGHTS_n
  hold the K influences, four a set (K = 8 gives two sets; three.js reads only the first).
- the affine track A_t may shear, which one TRS node cannot hold: A_t = T U S Vᵀ (SVD with U, V
  proper rotations, `_assets.affine_trs`) becomes three nested nodes, "Affine" (T, U),
  "AffineScale" (S) and "AffineInner" (Vᵀ), each animated. This is exact at frame times; between
  frames glTF interpolates the factors, not A_t. A constant track is authored once, unanimated.
  The joints (skinned) or the mesh node (blend shapes only) are children of "AffineInner"; a
  skinned mesh node sits at the scene root, as §3.7.3 ignores its own transform.
Keys are LINEAR at t / fps. A record without faces becomes a POINTS primitive.
"""

from __future__ import annotations

import base64
import os
import pathlib

import numpy as np

from ._assets import affine_trs, fold_ranges, skin_joints, skinned_extent
from ._errors import ApcaError
from ._files import atomic_write
from ._record import Record

_SUFFIXES = (".glb", ".gltf")
# glTF componentType codes (§3.6.2.2) and bufferView targets (§3.6.1.2).
_UBYTE, _USHORT, _UINT, _FLOAT = 5121, 5123, 5125, 5126
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_TYPES = {1: "SCALAR", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


def to_gltf(record: Record, path: str | os.PathLike) -> None:
    """Write a decoded record as a self-contained glTF 2.0 asset, atomically.

    Args:
        record: the decoded animation (`apca.decode(...)`), skinned or not.
        path: a file ending in .glb (binary, one buffer chunk) or .gltf (JSON, its buffer
            embedded as a base64 data URI).

    Frame t is the animation's key at t / record.fps seconds; `apca.decode_frames(record)[t]`
    is the scene's vertex positions there (in scene units, the record's coordinates).
    """
    import pygltflib

    path = pathlib.Path(path)
    if path.suffix.lower() not in _SUFFIXES:
        raise ValueError(f"glTF path must end in .glb or .gltf, got {str(path)!r}")
    gltf = _build(record, pygltflib)
    if path.suffix.lower() == ".glb":
        atomic_write(path, lambda fh: [fh.write(part) for part in gltf.save_to_bytes()])
        return
    blob = gltf.binary_blob()
    gltf.buffers[0].uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    gltf.set_binary_blob(None)
    text = gltf.gltf_to_json(separators=(",", ":"), indent=None)
    atomic_write(path, lambda fh: fh.write(text.encode()))


class _Blob:
    """One binary buffer, one bufferView per accessor, each 4-byte aligned (§3.6.2.4)."""

    def __init__(self, gltf, lib):
        self.gltf, self.lib = gltf, lib
        self.parts: list[bytes] = []
        self.size = 0

    def accessor(
        self,
        data: np.ndarray,
        *,
        target: int | None = None,
        bounds: bool = False,
        normalized: bool = False,
    ) -> int:
        data = np.ascontiguousarray(data)
        component = {
            np.dtype(np.float32): _FLOAT,
            np.dtype(np.uint32): _UINT,
            np.dtype(np.uint16): _USHORT,
            np.dtype(np.uint8): _UBYTE,
        }[data.dtype]
        width = 1 if data.ndim == 1 else int(np.prod(data.shape[1:]))
        raw = data.tobytes()
        view = self.lib.BufferView(
            buffer=0, byteOffset=self.size, byteLength=len(raw), target=target
        )
        if target == _ARRAY_BUFFER and data.itemsize * width % 4:
            raise ValueError(f"vertex attribute of {data.itemsize * width} bytes is not aligned")
        self.parts.append(raw + b"\0" * (-len(raw) % 4))
        self.size += len(self.parts[-1])
        self.gltf.bufferViews.append(view)
        flat = data.reshape(len(data), width)
        accessor = self.lib.Accessor(
            bufferView=len(self.gltf.bufferViews) - 1,
            componentType=component,
            count=len(data),
            type=_TYPES[width],
            normalized=True if normalized else None,
        )
        if bounds:
            accessor.min = [_number(v) for v in flat.min(axis=0)]
            accessor.max = [_number(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(accessor)
        return len(self.gltf.accessors) - 1


def _number(v) -> float | int:
    return int(v) if np.issubdtype(type(v), np.integer) else float(v)


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(q_wxyz[..., [1, 2, 3, 0]], dtype=np.float32)


def _build(record: Record, lib):
    gltf = lib.GLTF2(
        asset=lib.Asset(version="2.0", generator="apca (jaxsimp)"),
        scene=0,
        scenes=[lib.Scene(nodes=[0])],
        buffers=[lib.Buffer()],
    )
    blob = _Blob(gltf, lib)
    animation = lib.Animation(name="apca", samplers=[], channels=[])
    times = blob.accessor((np.arange(record.n_frames) / record.fps).astype(np.float32), bounds=True)

    def animate(node: int, path: str, values: np.ndarray) -> None:
        animation.samplers.append(
            lib.AnimationSampler(
                input=times, output=blob.accessor(values.astype(np.float32)), interpolation="LINEAR"
            )
        )
        animation.channels.append(
            lib.AnimationChannel(
                sampler=len(animation.samplers) - 1,
                target=lib.AnimationChannelTarget(node=node, path=path),
            )
        )

    # The affine chain: nodes 0 (T, U), 1 (S), 2 (Vᵀ).
    trs = affine_trs(record.affine)
    affine = np.asarray(record.affine)
    constant = bool(np.all(affine == affine[:1]))
    parts = (
        ("Affine", {"translation": trs.translation, "rotation": _xyzw(trs.outer)}),
        ("AffineScale", {"scale": trs.scale}),
        ("AffineInner", {"rotation": _xyzw(trs.inner)}),
    )
    for i, (name, fields) in enumerate(parts):
        node = lib.Node(name=name, children=[i + 1] if i < 2 else [])
        for field, values in fields.items():
            if constant:
                setattr(node, field, [float(v) for v in values[0]])
            else:
                animate(i, field, values)
        gltf.nodes.append(node)
    inner = gltf.nodes[2]

    rest, shapes, weights = fold_ranges(record)
    attributes = lib.Attributes(
        POSITION=blob.accessor(rest.astype(np.float32), target=_ARRAY_BUFFER, bounds=True)
    )
    primitive = lib.Primitive(attributes=attributes, mode=4 if record.faces is not None else 0)
    if record.faces is not None:
        faces = np.asarray(record.faces).reshape(-1)
        # The largest value of the index type is primitive restart, never an index (§3.7.2.1).
        kind = np.uint16 if record.n_vertices <= 0xFFFF else np.uint32
        primitive.indices = blob.accessor(faces.astype(kind), target=_ELEMENT_ARRAY_BUFFER)
    targets = []
    for axis, scaled in shapes.values():
        offsets = np.zeros((record.n_vertices, 3), np.float32)
        offsets[:, axis] = scaled
        targets.append({"POSITION": blob.accessor(offsets, target=_ARRAY_BUFFER, bounds=True)})
    mesh = lib.Mesh(name="Mesh", primitives=[primitive])
    if targets:
        primitive.targets = targets
        mesh.weights = [0.0] * len(targets)
        mesh.extras = {"targetNames": list(shapes)}
    gltf.meshes.append(mesh)
    mesh_node = len(gltf.nodes)
    gltf.nodes.append(lib.Node(name="Mesh", mesh=0))

    if record.skin is None:
        inner.children = [mesh_node]
    else:
        gltf.scenes[0].nodes.append(mesh_node)
        inner.children = _skin(
            record, gltf, lib, blob, attributes, animate, first_joint=len(gltf.nodes)
        )
        gltf.nodes[mesh_node].skin = 0
        lo, hi = skinned_extent(record)
        gltf.nodes[mesh_node].extras = {"skinnedExtent": [lo.tolist(), hi.tolist()]}
    primitive.attributes = attributes
    if targets:
        animate(mesh_node, "weights", weights.reshape(-1))
    if animation.channels:
        gltf.animations.append(animation)
    gltf.set_binary_blob(b"".join(blob.parts))
    gltf.buffers[0].byteLength = blob.size
    return gltf


def _skin(
    record: Record, gltf, lib, blob: _Blob, attributes, animate, *, first_joint: int
) -> list[int]:
    """Author the skin's joints, skin and vertex attributes; returns the root joints' nodes.
    With a hierarchy (1.5) each joint is its parent's child node and animates its local TRS
    (`Joints.local`), so glTF's node tree composes the world transforms."""
    skin = record.skin
    joints = skin_joints(record)
    n_bones = skin.n_bones
    rotations, translations = joints.local()
    parents = joints.parents
    roots = []
    for j in range(n_bones):
        gltf.nodes.append(lib.Node(name=f"joint_{j:03d}"))
        node = first_joint + j
        animate(node, "translation", translations[:, j])
        animate(node, "rotation", _xyzw(rotations[:, j]))
        if parents is None or parents[j] < 0:
            roots.append(node)
        else:
            parent = gltf.nodes[first_joint + int(parents[j])]
            parent.children = [*(parent.children or []), node]
    # Column-major 4x4 (§3.6.2.2): the translation is elements 12..14.
    inverse_bind = np.broadcast_to(np.eye(4, dtype=np.float32), (n_bones, 4, 4)).copy()
    inverse_bind[:, 3, :3] = -joints.centres
    gltf.skins.append(
        lib.Skin(
            name="Skin",
            inverseBindMatrices=blob.accessor(inverse_bind.reshape(n_bones, 16)),
            joints=list(range(first_joint, first_joint + n_bones)),
            skeleton=0,
        )
    )
    indices, weights = _influence_sets(skin.indices, skin.weights)
    kind = np.uint8 if n_bones <= 256 else np.uint16
    for s in range(indices.shape[1] // 4):
        setattr(
            attributes,
            f"JOINTS_{s}",
            blob.accessor(indices[:, 4 * s : 4 * s + 4].astype(kind), target=_ARRAY_BUFFER),
        )
        setattr(
            attributes,
            f"WEIGHTS_{s}",
            blob.accessor(weights[:, 4 * s : 4 * s + 4], target=_ARRAY_BUFFER),
        )
    return roots


def _influence_sets(indices: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joints [V, 4n] and float32 weights [V, 4n] as §3.7.3.1 wants them: a joint at most once
    per vertex (repeats merged), heaviest first, unused slots joint 0 weight 0, and each float32
    row summing to 1 (the heaviest weight takes the rounding)."""
    n_vertices, k = indices.shape
    width = 4 * max(1, -(-k // 4))
    order = np.argsort(indices, axis=1, kind="stable")
    idx = np.take_along_axis(np.asarray(indices, np.int64), order, axis=1)
    w = np.take_along_axis(np.asarray(weights, np.float64), order, axis=1)
    for c in range(1, k):  # sorted rows: a run of one joint gathers its weight in its last slot
        repeat = idx[:, c] == idx[:, c - 1]
        w[repeat, c] += w[repeat, c - 1]
        w[repeat, c - 1] = 0.0
    idx = np.where(w > 0, idx, 0)
    heavy = np.argsort(-w, axis=1, kind="stable")
    idx, w = np.take_along_axis(idx, heavy, axis=1), np.take_along_axis(w, heavy, axis=1)
    out_idx = np.zeros((n_vertices, width), np.int64)
    out_w = np.zeros((n_vertices, width), np.float32)
    out_idx[:, :k], out_w[:, :k] = idx, w.astype(np.float32)
    with np.errstate(invalid="ignore", divide="ignore"):
        out_w /= out_w.sum(axis=1, keepdims=True, dtype=np.float32)
    out_w[:, 0] = 1.0 - out_w[:, 1:].sum(axis=1, dtype=np.float32)
    if not np.isfinite(out_w).all():
        raise ApcaError("a skinned vertex has no positive weight")
    return out_idx, out_w
