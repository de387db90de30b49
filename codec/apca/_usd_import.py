"""Animated meshes read from USD stages, as frames ready to encode.

Two sources are evaluated (see `_usd_export`):
- a point cache: a Mesh (or Points) prim whose `points` are time-sampled;
- a UsdSkel-skinned mesh (joints and/or blend shapes under a SkelRoot, such as `apca.to_usd`
  writes): Pixar's evaluator `UsdSkel.BakeSkinning` bakes it on the session layer (the file is
  never touched). It bakes at the time samples of the skinning inputs; between them USD's linear
  interpolation of the baked points applies.
Every frame is returned in world space: the prim's points times its local-to-world matrix at that
time code, so a SkelRoot's animated transform (the affine track of an .apca asset) is included.

`read_usd_skinning` reads the skinning itself instead of its bake, for `apca.encode(skin=...)`:
UsdSkel's skinning transforms (`UsdSkel.SkeletonQuery.ComputeSkinningTransforms`, row vectors,
p' = Σ_k w · (p · G) · M_j with G the geomBindTransform) times the skeleton's local-to-world
matrix, turned into the codec's column-vector rotation and translation per frame and joint.
"""

from __future__ import annotations

import dataclasses
import math
import os
import pathlib

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel

from ._errors import ApcaError
from ._files import Animation, check_faces, check_frames

RIGID_TOLERANCE = 1e-4  # max |RᵀR − I| of a joint's 3×3 (float32 quaternions give ~1e-7)


def read_usd_animation(
    path: str | os.PathLike,
    *,
    prim: str | None = None,
    frames: tuple[int, int | None] | None = None,
) -> Animation:
    """Evaluate an animated mesh of a USD file at consecutive time codes.

    Args:
        path: a .usd/.usda/.usdc/.usdz file.
        prim: absolute path of the Mesh or Points prim, e.g. "/Anim/Root/Mesh"; None picks the
            stage's only one.
        frames: half-open range (a, b) of time codes a, a+1, ..., b-1, e.g. (1001, 1101), within
            the stage's time range where it has one; b = None runs to endTimeCode. None takes the
            stage's startTimeCode..endTimeCode (both included) or, for a point cache on a stage
            without a time range, the time samples of its points.

    Returns:
        `apca.Animation`: frames float32 [F, V, 3] in world space, faces int32 [T, 3] (polygons
        fan-triangulated; None for Points), fps = the stage's timeCodesPerSecond.

    Raises:
        ApcaError: the file cannot be opened, the prim is missing or not a mesh (the message lists
            the mesh prims found), or the point count changes (the message names the time code).
    """
    path = pathlib.Path(path)
    return _read_stage(path, lambda stage: _evaluate(stage, prim, frames, path))


def _evaluate(
    stage: Usd.Stage, prim: str | None, frames: tuple[int, int | None] | None, path: pathlib.Path
) -> Animation:
    geom = _find_geometry(stage, prim, path)
    skel_root = UsdSkel.Root.Find(geom.GetPrim())
    skinned = bool(skel_root) and geom.GetPrim().HasAPI(UsdSkel.BindingAPI)
    times = _time_codes(stage, geom, frames, skinned=skinned, path=path)
    if skinned:
        # BakeSkinning writes at times scaled by session/root timeCodesPerSecond: make that ratio 1.
        stage.GetSessionLayer().timeCodesPerSecond = stage.GetTimeCodesPerSecond()
        stage.SetEditTarget(stage.GetSessionLayer())
        if not UsdSkel.BakeSkinning(skel_root, Gf.Interval(times[0], times[-1])):
            raise ApcaError(f"UsdSkel could not skin {skel_root.GetPath()} in {str(path)!r}")
    where = f"{path} {geom.GetPath()}"
    out = _world_points(geom, times, where)
    check_frames(out, where)  # NaN/Inf points, or a transform whose projective w is 0
    faces = _triangles(UsdGeom.Mesh(geom.GetPrim())) if geom.GetPrim().IsA(UsdGeom.Mesh) else None
    if faces is not None:
        faces = check_faces(faces, out.shape[1], where)
    fps = float(stage.GetTimeCodesPerSecond())
    if not (math.isfinite(fps) and fps > 0):
        raise ApcaError(f"{path}: timeCodesPerSecond must be a positive number, got {fps}")
    return Animation(out, faces, fps)


def _usd_message(error: Tf.ErrorException) -> str:
    """USD's error text on one line; its messages quote the file's bytes, which need not be
    UTF-8 (str() of the exception then raises UnicodeDecodeError)."""
    parts = []
    for e in error.args:
        try:
            parts.append(" ".join(str(getattr(e, "commentary", e)).split()))
        except UnicodeDecodeError:
            parts.append("(message not valid UTF-8)")
    return "; ".join(parts)


def _mesh_prims(stage: Usd.Stage) -> list[str]:
    return [
        str(p.GetPath()) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) or p.IsA(UsdGeom.Points)
    ]


def _find_geometry(stage: Usd.Stage, prim: str | None, path: pathlib.Path) -> UsdGeom.PointBased:
    found = _mesh_prims(stage)
    listing = ", ".join(found) if found else "none"
    if prim is None:
        if len(found) != 1:
            raise ApcaError(
                f"{str(path)!r} holds {len(found)} mesh prims ({listing}); name one with prim="
            )
        prim = found[0]
    valid = Sdf.Path.IsValidPathString(prim) and Sdf.Path(prim).IsAbsolutePath()
    target = stage.GetPrimAtPath(prim) if valid else Usd.Prim()
    if not target:
        raise ApcaError(f"no prim {prim!r} in {str(path)!r}; mesh prims found: {listing}")
    if not (target.IsA(UsdGeom.Mesh) or target.IsA(UsdGeom.Points)):
        raise ApcaError(
            f"prim {prim!r} in {str(path)!r} is a {target.GetTypeName() or 'typeless prim'}, "
            f"not a Mesh or Points; mesh prims found: {listing}"
        )
    return UsdGeom.PointBased(target)


def _time_codes(
    stage: Usd.Stage,
    geom: UsdGeom.PointBased,
    frames: tuple[int, int | None] | None,
    *,
    skinned: bool,
    path: pathlib.Path,
) -> np.ndarray:
    ranged = stage.HasAuthoredTimeCodeRange()
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    if frames is not None:
        a, b = frames
        if b is None:
            if not ranged:
                raise ApcaError(
                    f"{str(path)!r} has no time range (startTimeCode/endTimeCode); pass "
                    "frames=(a, b)"
                )
            b = math.floor(end) + 1
        if not (isinstance(a, int) and isinstance(b, int) and a < b):
            raise ValueError(f"frames must be a range (a, b) of ints with a < b, got {frames!r}")
        # Outside its range a stage holds the first or last sample: frames there would be copies.
        if ranged and (a < start or b - 1 > end):
            raise ApcaError(
                f"frames {a}:{b} lie outside the time range {start:g}..{end:g} of {str(path)!r}"
            )
        return np.arange(a, b, dtype=np.float64)
    if ranged:
        return start + np.arange(math.floor(end - start) + 1, dtype=np.float64)
    samples = geom.GetPointsAttr().GetTimeSamples()
    if skinned or not samples:
        raise ApcaError(
            f"{str(path)!r} has no time range (startTimeCode/endTimeCode); pass frames=(a, b)"
        )
    return np.asarray(samples, dtype=np.float64)


def _world_points(geom: UsdGeom.PointBased, times: np.ndarray, where: str) -> np.ndarray:
    attr = geom.GetPointsAttr()
    out = None
    for t, time in enumerate(times):
        value = attr.Get(time)  # None where the sample is blocked or the value unreadable
        points = np.zeros(0) if value is None else np.asarray(value, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ApcaError(f"{where}: no [N, 3] points at time code {time:g}: {value!r:.80}")
        if out is None:
            out = np.empty((len(times), len(points), 3), dtype=np.float32)
        if points.shape != out.shape[1:]:
            raise ApcaError(
                f"{geom.GetPath()} has {len(points)} points at time code {time:g}, "
                f"but {out.shape[1]} at time code {times[0]:g}: the point count must not vary"
            )
        out[t] = _transform(points, np.asarray(geom.ComputeLocalToWorldTransform(time)))
    return out


def _transform(points: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Row-vector points [N, 3] times a 4x4 matrix, with the projective divide Gf applies."""
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):  # check_frames reports
        h = points @ matrix[:3] + matrix[3]
        return h[:, :3] / h[:, 3:]


def _triangles(mesh: UsdGeom.Mesh) -> np.ndarray:
    """Fan-triangulate the mesh's polygons; int32 [T, 3], counter-clockwise (right-handed)."""
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get() or [], dtype=np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get() or [], dtype=np.int64)
    if counts.size and (counts.min() < 3 or counts.sum() != indices.size):
        raise ApcaError(
            f"{mesh.GetPath()} has faceVertexCounts summing to {counts.sum()} (min {counts.min()}) "
            f"for {indices.size} faceVertexIndices; every face needs at least 3"
        )
    first = np.cumsum(counts) - counts
    fans = counts - 2
    face = np.repeat(np.arange(counts.size), fans)
    corner = np.arange(fans.sum()) - np.repeat(np.cumsum(fans) - fans, fans)
    base = first[face]
    triangles = np.stack(
        [indices[base], indices[base + corner + 1], indices[base + corner + 2]], axis=1
    )
    if mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded:
        triangles = triangles[:, ::-1]
    return triangles.astype(np.int32)


@dataclasses.dataclass(frozen=True, eq=False)
class UsdSkinning:
    """The linear blend skinning of a UsdSkel-skinned mesh, in world space.

    frame_t = Σ_k weights[:, k] · (rotations[t, j] @ rest + translations[t, j]), j = indices[:, k]
    (column vectors), the form `apca.encode(skin=...)` takes. Blend shapes, where the mesh has
    them, are not in it: the encoder codes what the skin leaves as corrective shapes.

    Attributes:
        rest: float64 [V, 3], the mesh's points times its geomBindTransform (the bind pose).
        indices: int32 [V, K] joints (in `joints` order); weights: float64 [V, K], rows sum to 1.
        rotations: float64 [F, B, 3, 3] rotation matrices; translations: float64 [F, B, 3].
        joints: the skeleton's B joint paths; times: float64 [F] the time codes read.
        blend_shapes: whether the mesh also has blend shapes (the skin alone then differs from
            the baked frames by them).
    """

    rest: np.ndarray
    indices: np.ndarray
    weights: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray
    joints: tuple[str, ...]
    times: np.ndarray
    blend_shapes: bool

    @property
    def parents(self) -> np.ndarray | None:
        """int32 [B]: each joint's parent by UsdSkel's topology (the joint path above it, −1 a
        root), or None where a parent follows its child (the codec's hierarchy needs parents
        first: the tracks then stay in world space)."""
        where = {path: i for i, path in enumerate(self.joints)}
        out = np.array(
            [where.get(p.rpartition("/")[0], -1) if "/" in p else -1 for p in self.joints],
            np.int32,
        )
        return out if (out < np.arange(len(out))).all() else None

    def frames(self) -> np.ndarray:
        """float64 [F, V, 3]: the skinned points, no blend shapes."""
        moved = np.einsum("fbij,vj->fvbi", self.rotations, self.rest)
        moved = moved + self.translations[:, None]
        v = np.arange(len(self.rest))[:, None]
        return np.einsum("fvki,vk->fvi", moved[:, v, self.indices], self.weights)


def read_usd_skinning(
    path: str | os.PathLike,
    *,
    prim: str | None = None,
    frames: tuple[int, int | None] | None = None,
    tolerance: float = RIGID_TOLERANCE,
) -> UsdSkinning:
    """The skeleton, weights and joint tracks of a UsdSkel-skinned mesh, without baking.

    Args:
        path, prim, frames: as for `read_usd_animation`; the same time codes are read, so its
            frames and this skinning line up.
        tolerance: the largest |RᵀR − I| (entry-wise) a joint's world-space 3×3 may have, > 0.

    Returns:
        `apca.UsdSkinning`, ready for `apca.encode(frames, skin=...)`.

    Raises:
        ApcaError: the mesh is not bound to a UsdSkel skeleton with joint influences, its
            skinning method is not classic linear, its points are time-sampled, a weight row
            sums to 0, or a joint transform (times the skeleton's world matrix) scales or shears
            (not rigid within `tolerance`: the codec's skin holds rotations and translations
            only, so such a stage must be baked, `read_usd_animation`); the message says which.
    """
    if not (isinstance(tolerance, (int, float)) and tolerance > 0):
        raise ValueError(f"tolerance must be a number > 0, got {tolerance!r}")
    path = pathlib.Path(path)
    return _read_stage(path, lambda stage: _skinning(stage, prim, frames, path, float(tolerance)))


def _read_stage(path: pathlib.Path, read):
    """`read(stage)` of the stage at `path`; USD's Tf errors become ApcaError naming the file."""
    if not path.is_file():
        raise FileNotFoundError(f"no USD file at {str(path)!r}")
    try:
        stage = Usd.Stage.Open(str(path), load=Usd.Stage.LoadAll)
    except Tf.ErrorException as error:
        raise ApcaError(f"USD cannot open {str(path)!r}: {_usd_message(error)}") from None
    try:  # crate files load values lazily: damage shows up as Tf errors while evaluating
        return read(stage)
    except Tf.ErrorException as error:
        raise ApcaError(f"USD cannot read {str(path)!r}: {_usd_message(error)}") from None


def _skinning(
    stage: Usd.Stage,
    prim: str | None,
    frames: tuple[int, int | None] | None,
    path: pathlib.Path,
    tolerance: float,
) -> UsdSkinning:
    geom = _find_geometry(stage, prim, path)
    where = f"{path} {geom.GetPath()}"
    skel_root = UsdSkel.Root.Find(geom.GetPrim())
    binding = UsdSkel.BindingAPI(geom.GetPrim())
    skeleton = binding.GetInheritedSkeleton() if skel_root else UsdSkel.Skeleton()
    if not (skel_root and geom.GetPrim().HasAPI(UsdSkel.BindingAPI) and skeleton):
        raise ApcaError(f"{where} is not bound to a UsdSkel skeleton under a SkelRoot")
    times = _time_codes(stage, geom, frames, skinned=True, path=path)
    cache = UsdSkel.Cache()
    cache.Populate(skel_root, Usd.TraverseInstanceProxies())
    query = cache.GetSkinningQuery(geom.GetPrim())
    skel_query = cache.GetSkelQuery(skeleton)
    if not (query and query.HasJointInfluences() and skel_query):
        raise ApcaError(f"{where} has no joint influences (jointIndices/jointWeights)")
    method = query.GetSkinningMethod()
    if method != UsdSkel.Tokens.classicLinear:
        raise ApcaError(f"{where} uses skel:skinningMethod {method!r}, not classicLinear")
    if geom.GetPointsAttr().GetNumTimeSamples() > 1:
        raise ApcaError(f"{where} has time-sampled points: its rest pose is not one shape")
    points = np.asarray(geom.GetPointsAttr().Get(times[0]), dtype=np.float64).reshape(-1, 3)
    bind = np.asarray(query.GetGeomBindTransform(times[0]), dtype=np.float64)
    rest = _transform(points, bind)
    influences = query.ComputeVaryingJointInfluences(len(points), times[0])
    if not influences:
        raise ApcaError(f"{where}: UsdSkel cannot read its joint influences")
    k = query.GetNumInfluencesPerComponent()
    indices = np.asarray(influences[0], dtype=np.int64).reshape(len(points), k)
    weights = np.asarray(influences[1], dtype=np.float64).reshape(len(points), k)
    joints = tuple(str(j) for j in skel_query.GetJointOrder())
    order = query.GetJointOrder()
    if order:  # the mesh's skel:joints: its indices name joints in that order
        position = {name: j for j, name in enumerate(joints)}
        missing = [str(n) for n in order if str(n) not in position]
        if missing:
            raise ApcaError(f"{where}: skel:joints names {missing[0]!r}, not a skeleton joint")
        indices = np.asarray([position[str(n)] for n in order], dtype=np.int64)[indices]
    if indices.size and (indices.min() < 0 or indices.max() >= len(joints)):
        raise ApcaError(f"{where}: jointIndices outside 0..{len(joints) - 1}")
    sums = weights.sum(axis=1, keepdims=True)
    if not np.all(sums > 0):
        vertex = int(np.flatnonzero(~(sums[:, 0] > 0))[0])
        raise ApcaError(f"{where}: the joint weights of vertex {vertex} sum to {sums[vertex, 0]}")
    rotations = np.empty((len(times), len(joints), 3, 3))
    translations = np.empty((len(times), len(joints), 3))
    skel_xform = UsdGeom.Xformable(skeleton.GetPrim())
    for t, time in enumerate(times):
        m = np.asarray(skel_query.ComputeSkinningTransforms(time), dtype=np.float64)
        m = m.reshape(len(joints), 4, 4) @ np.asarray(skel_xform.ComputeLocalToWorldTransform(time))
        r = m[:, :3, :3].transpose(0, 2, 1)  # row vectors (p · M) to columns (R p)
        deviation = np.abs(r.transpose(0, 2, 1) @ r - np.eye(3)).max(axis=(1, 2))
        bad = np.flatnonzero(
            ~(deviation <= tolerance) | (np.linalg.det(r) <= 0) | np.any(m[:, :3, 3] != 0, axis=1)
        )
        if bad.size:
            j = int(bad[0])
            raise ApcaError(
                f"{where}: joint {joints[j]!r} at time code {time:g} is not rigid (|RᵀR − I| = "
                f"{deviation[j]:.3g} > {tolerance:g}, or a reflection or projective part): the "
                "codec's skin holds rotations and translations only; bake the frames instead"
            )
        rotations[t] = r
        translations[t] = m[:, 3, :3]
    return UsdSkinning(
        rest=rest,
        indices=indices.astype(np.int32),
        weights=weights / sums,
        rotations=rotations,
        translations=translations,
        joints=joints,
        times=times,
        blend_shapes=bool(query.HasBlendShapes()),
    )
