"""Animated meshes read from USD stages, as frames ready to encode.

Two sources are evaluated (see `_usd_export`):
- a point cache: a Mesh (or Points) prim whose `points` are time-sampled;
- a UsdSkel-skinned mesh (joints and/or blend shapes under a SkelRoot, such as `apca.to_usd`
  writes): Pixar's evaluator `UsdSkel.BakeSkinning` bakes it on the session layer (the file is
  never touched). It bakes at the time samples of the skinning inputs; between them USD's linear
  interpolation of the baked points applies.
Every frame is returned in world space: the prim's points times its local-to-world matrix at that
time code, so a SkelRoot's animated transform (the affine track of an .apca asset) is included.
"""

from __future__ import annotations

import math
import os
import pathlib

import numpy as np
from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel

from ._errors import ApcaError
from ._files import Animation, check_faces, check_frames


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
    if not path.is_file():
        raise FileNotFoundError(f"no USD file at {str(path)!r}")
    try:
        stage = Usd.Stage.Open(str(path), load=Usd.Stage.LoadAll)
    except Tf.ErrorException as error:
        raise ApcaError(f"USD cannot open {str(path)!r}: {_usd_message(error)}") from None
    try:  # crate files load values lazily: damage shows up as Tf errors while evaluating
        return _evaluate(stage, prim, frames, path)
    except Tf.ErrorException as error:
        raise ApcaError(f"USD cannot read {str(path)!r}: {_usd_message(error)}") from None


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
