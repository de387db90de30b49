"""Decoded .apca records as native USD playback assets (UsdSkel blend shapes + an animated matrix).

The record's animation P_t = A_t (M + sum_i c_{t,i} B_i) (thesis ch. 5; Lee et al., IEICE E90-D(7),
2007) maps one to one onto UsdSkel (Pixar's skeletal schema: blend shapes and transforms): the
rest points are the mean shape, each
per-axis basis is one `BlendShape` whose offsets are e_a B_{a,i}, the coefficients are the
time-sampled `blendShapeWeights` of a `SkelAnimation`, and A_t is the time-sampled
`xformOp:transform` of the `SkelRoot` (USD multiplies row vectors, so the matrix stored is A_tᵀ).

Blender clamps shape-key values to [0, 1] and UsdSkel does not, so each coefficient's range is
folded into the asset, which is exact:
    M' = M + sum_i cmin_i B_i,   B'_i = (cmax_i - cmin_i) B_i,
    w_{t,i} = (c_{t,i} - cmin_i) / (cmax_i - cmin_i).
A basis whose coefficient is constant (cmax == cmin) is folded into M' whole and emits no shape.

Layout written under `prim_path` (e.g. /Anim):
    Xform  /Anim                          (the stage's defaultPrim when a file is written)
      SkelRoot  Root                      xformOp:transform = A_tᵀ per time code
        Skeleton  Skeleton                no joints; skel:animationSource -> Animation
          SkelAnimation  Animation        blendShapes, blendShapeWeights per time code
        Mesh  Mesh                        points = M', skel:blendShapes, a BlendShape per basis
A record without faces becomes a point cache instead: Xform /Anim -> Points `Points` whose
points are the decoded frames X_t per time code.
"""

from __future__ import annotations

import os
import pathlib

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from ._assets import fold_ranges as _fold_ranges
from ._assets import skin_joints, skinned_extent
from ._decode import decode_frames
from ._errors import ApcaError
from ._record import Record

_SUFFIXES = (".usda", ".usdc", ".usd")
# Frames decoded at once while scanning extents: bounds memory at _CHUNK * V * 3 float64.
_CHUNK = 64
# Points have no surface to draw; this width (a fraction of the bbox diagonal) makes them visible.
_POINT_WIDTH = 0.005


def to_usd(
    record: Record,
    path_or_stage: str | os.PathLike | Usd.Stage,
    *,
    prim_path: str = "/Anim",
    up_axis: str = "Y",
    meters_per_unit: float | int = 1.0,
    time_code_start: float | int = 0,
) -> None:
    """Write a decoded record as a self-contained USD animation.

    Args:
        record: the decoded animation (`apca.decode(...)`).
        path_or_stage: a file path ending in .usda (text), .usdc or .usd (binary crate), written
            atomically (temporary file, then rename); or an open `Usd.Stage`, authored in its
            current edit target.
        prim_path: absolute path of the Xform that holds the asset, e.g. "/Anim" or
            "/World/Chars/Hero"; missing ancestors become Xforms. In a file, the root prim of
            this path is the defaultPrim.
        up_axis: the up axis of the record's coordinates, "Y" or "Z".
        meters_per_unit: metres per unit of the record's coordinates, e.g. 0.01 for centimetres.
        time_code_start: time code of frame 0, e.g. 1001.

    A file gets `up_axis`, `meters_per_unit`, timeCodesPerSecond = framesPerSecond = record.fps
    and the time range as stage metadata. An existing stage keeps its own metadata: frame t is
    placed at time code time_code_start + t * stage.timeCodesPerSecond / record.fps, and where the
    stage's up axis or units differ, the Xform at `prim_path` gets the transform that converts.
    """
    up_axis = _check_options(prim_path, up_axis, meters_per_unit)
    meters_per_unit, time_code_start = float(meters_per_unit), float(time_code_start)
    if isinstance(path_or_stage, Usd.Stage):
        stage = path_or_stage
        time_scale = stage.GetTimeCodesPerSecond() / record.fps
        root = _define_xform(stage, prim_path)
        _author_conversion(root, stage, up_axis=up_axis, meters_per_unit=meters_per_unit)
        _author_asset(record, stage, Sdf.Path(prim_path), time_code_start, time_scale)
        return
    path = _check_path(path_or_stage)
    stage = Usd.Stage.CreateInMemory()
    root = _define_xform(stage, prim_path)
    stage.SetDefaultPrim(stage.GetPrimAtPath(root.GetPath().GetPrefixes()[0]))
    UsdGeom.SetStageUpAxis(stage, up_axis)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    stage.SetTimeCodesPerSecond(record.fps)
    stage.SetFramesPerSecond(record.fps)
    stage.SetStartTimeCode(time_code_start)
    stage.SetEndTimeCode(time_code_start + record.n_frames - 1)
    _author_asset(record, stage, root.GetPath(), time_code_start, 1.0)
    _export_atomically(stage.GetRootLayer(), path)


def reference_usd(
    record: Record,
    stage: Usd.Stage,
    layer_path: str | os.PathLike,
    *,
    prim_path: str = "/Anim",
    up_axis: str = "Y",
    meters_per_unit: float | int = 1.0,
    time_code_start: float | int = 0,
) -> Usd.Prim:
    """Write the record as its own asset file and reference it into an existing stage.

    This is how an asset is usually brought into a shot: the shot layer holds one reference
    (with a time offset), the animation stays in its own file.

    Args:
        record: the decoded animation.
        stage: the stage that receives the reference (authored in its current edit target).
        layer_path: the asset file to write (.usda/.usdc/.usd), e.g. "anim/hero.usdc". The
            reference is written relative to the stage's root layer where that is a file.
        prim_path: the referencing prim, e.g. "/World/Hero"; its name is also the asset's
            defaultPrim.
        up_axis, meters_per_unit: of the record's coordinates; a conversion to the stage's
            metadata is authored on the referencing prim where they differ.
        time_code_start: time code in `stage` where frame 0 plays, e.g. 1001. USD scales the
            asset's time codes by the ratio of timeCodesPerSecond itself.

    Returns:
        the referencing prim.
    """
    up_axis = _check_options(prim_path, up_axis, meters_per_unit)
    meters_per_unit = float(meters_per_unit)
    layer_path = _check_path(layer_path)
    to_usd(
        record,
        layer_path,
        prim_path=f"/{Sdf.Path(prim_path).name}",
        up_axis=up_axis,
        meters_per_unit=meters_per_unit,
    )
    asset = str(layer_path.resolve())
    root_file = stage.GetRootLayer().realPath
    if root_file:
        asset = os.path.relpath(asset, os.path.dirname(root_file))
        asset = asset if asset.startswith(".") else f"./{asset}"
    prim = _define_xform(stage, prim_path)
    _author_conversion(prim, stage, up_axis=up_axis, meters_per_unit=meters_per_unit)
    prim.GetPrim().GetReferences().AddReference(
        asset, Sdf.LayerOffset(offset=float(time_code_start))
    )
    return prim.GetPrim()


def _check_options(prim_path: str, up_axis: str, meters_per_unit: float | int) -> str:
    valid = Sdf.Path.IsValidPathString(prim_path) and Sdf.Path(prim_path).IsAbsolutePath()
    if not (valid and Sdf.Path(prim_path).IsAbsoluteRootOrPrimPath()):
        raise ValueError(f"prim_path must be an absolute prim path like '/Anim', got {prim_path!r}")
    if prim_path == "/":
        raise ValueError("prim_path must name a prim, got '/'")
    if up_axis.upper() not in ("Y", "Z"):
        raise ValueError(f"up_axis must be 'Y' or 'Z', got {up_axis!r}")
    if not (np.isfinite(meters_per_unit) and meters_per_unit > 0):
        raise ValueError(
            f"meters_per_unit must be a positive finite number, got {meters_per_unit!r}"
        )
    return up_axis.upper()


def _check_path(path: str | os.PathLike) -> pathlib.Path:
    path = pathlib.Path(path)
    if path.suffix not in _SUFFIXES:
        raise ValueError(f"USD path must end in .usda, .usdc or .usd, got {str(path)!r}")
    return path


def _export_atomically(layer: Sdf.Layer, path: pathlib.Path) -> None:
    from jaxsimp.internal import export_usd_layer

    try:
        export_usd_layer(layer, path)
    except OSError as err:
        raise ApcaError(f"{path}: cannot write: {err}") from err


def _define_xform(stage: Usd.Stage, prim_path: str) -> UsdGeom.Xform:
    for prefix in Sdf.Path(prim_path).GetPrefixes()[:-1]:
        if not stage.GetPrimAtPath(prefix):
            UsdGeom.Xform.Define(stage, prefix)
    return UsdGeom.Xform.Define(stage, prim_path)


def _author_conversion(
    xform: UsdGeom.Xform, stage: Usd.Stage, *, up_axis: str, meters_per_unit: float
) -> None:
    """Author on `xform` the matrix from the record's axis/units to the stage's, if they differ."""
    stage_up = str(UsdGeom.GetStageUpAxis(stage))
    scale = meters_per_unit / UsdGeom.GetStageMetersPerUnit(stage)
    if stage_up == up_axis and scale == 1.0:
        return
    # Rows are the images of x, y, z (USD multiplies row vectors): Y-up into Z-up sends +y to
    # +z and +z to -y (+90° about x); Z-up into Y-up is the inverse. Exact entries, no trig.
    rotation = np.eye(3)
    if (up_axis, stage_up) == ("Y", "Z"):
        rotation = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    elif (up_axis, stage_up) == ("Z", "Y"):
        rotation = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])
    matrix = np.eye(4)
    matrix[:3, :3] = scale * rotation
    xform.MakeMatrixXform().Set(Gf.Matrix4d(matrix.tolist()))


def _author_asset(
    record: Record, stage: Usd.Stage, root: Sdf.Path, start: float, time_scale: float
) -> None:
    times = start + np.arange(record.n_frames) * time_scale
    if record.faces is None:
        _author_points(record, stage, root.AppendChild("Points"), times)
        return
    if record.skin is not None:
        _author_skinned(record, stage, root, times)
        return
    lo, hi = _normalised_extent(record)
    skel_root = UsdSkel.Root.Define(stage, root.AppendChild("Root"))
    matrix = skel_root.AddTransformOp()
    for t, time in enumerate(times):
        matrix.Set(Gf.Matrix4d(record.affine[t].T.tolist()), time)
    extent = Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]).astype(np.float32))
    skel_root.CreateExtentAttr(extent)
    skeleton = UsdSkel.Skeleton.Define(stage, skel_root.GetPath().AppendChild("Skeleton"))
    animation = UsdSkel.Animation.Define(stage, skeleton.GetPath().AppendChild("Animation"))
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [animation.GetPath()]
    )

    rest, shapes, weights = _fold_ranges(record)
    mesh, binding = _author_mesh(stage, skel_root, skeleton, rest, record.faces, extent)
    _author_blend_shapes(stage, mesh, binding, animation, shapes, weights, times, sparse=False)


def _author_mesh(stage, skel_root, skeleton, rest: np.ndarray, faces, extent):
    """The triangle Mesh under `skel_root` with points `rest`, bound to `skeleton`: (mesh, its
    UsdSkel.BindingAPI)."""
    mesh = UsdGeom.Mesh.Define(stage, skel_root.GetPath().AppendChild("Mesh"))
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(rest.astype(np.float32)))
    faces = np.asarray(faces, dtype=np.int32)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, dtype=np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.reshape(-1)))
    # The decoded surface is the polygon mesh itself; the schema's default would subdivide it.
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(extent)
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
    return mesh, binding


def _author_blend_shapes(
    stage, mesh, binding, animation, shapes, weights: np.ndarray, times, *, sparse: bool
) -> None:
    """One BlendShape per folded basis (`_fold_ranges`' shapes: name → (axis, offsets)), bound
    to the mesh, and their weights per time code on the animation. sparse: write `pointIndices`
    and only the non-zero offsets of a shape where that is smaller."""
    targets = []
    for name, (axis, scaled) in shapes.items():
        shape = UsdSkel.BlendShape.Define(stage, mesh.GetPath().AppendChild(name))
        nonzero = np.flatnonzero(scaled)
        # Sparse offsets cost 16 bytes a point (index + vec3f) against 12 dense.
        if sparse and 4 * len(nonzero) < 3 * len(scaled):
            offsets = np.zeros((len(nonzero), 3), np.float32)
            offsets[:, axis] = scaled[nonzero]
            shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(nonzero.astype(np.int32)))
        else:
            offsets = np.zeros((len(scaled), 3), np.float32)
            offsets[:, axis] = scaled
        shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(offsets))
        targets.append(shape.GetPath())
    names = list(shapes)
    binding.CreateBlendShapesAttr(Vt.TokenArray(names))
    binding.CreateBlendShapeTargetsRel().SetTargets(targets)
    animation.CreateBlendShapesAttr(Vt.TokenArray(names))
    weight_attr = animation.CreateBlendShapeWeightsAttr()
    weights32 = weights.astype(np.float32)
    for t, time in enumerate(times):
        weight_attr.Set(Vt.FloatArray.FromNumpy(weights32[t]), time)


def _normalised_chunks(record: Record):
    """Yield (first frame, normalised frames Y [n, V, 3]) over the record, _CHUNK frames at a
    time."""
    for t0 in range(0, record.n_frames, _CHUNK):
        t1 = min(t0 + _CHUNK, record.n_frames)
        y = np.repeat(np.asarray(record.mean, dtype=np.float64)[None], t1 - t0, axis=0)
        for a in range(3):
            y[:, :, a] += np.asarray(record.coeffs[a][t0:t1], dtype=np.float64) @ np.asarray(
                record.bases[a]
            )
        yield t0, y


def _normalised_extent(record: Record) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for _, y in _normalised_chunks(record):
        lo, hi = np.minimum(lo, y.min(axis=(0, 1))), np.maximum(hi, y.max(axis=(0, 1)))
    return lo, hi


def _author_points(record: Record, stage: Usd.Stage, path: Sdf.Path, times: np.ndarray) -> None:
    points = UsdGeom.Points.Define(stage, path)
    attr = points.CreatePointsAttr()
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for t0 in range(0, record.n_frames, _CHUNK):
        x = decode_frames(record, t0, min(t0 + _CHUNK, record.n_frames))
        lo, hi = np.minimum(lo, x.min(axis=(0, 1))), np.maximum(hi, x.max(axis=(0, 1)))
        for t, frame in enumerate(x, start=t0):
            attr.Set(Vt.Vec3fArray.FromNumpy(frame), times[t])
    points.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]).astype(np.float32)))
    width = _POINT_WIDTH * float(np.linalg.norm(hi - lo))
    points.CreateWidthsAttr(Vt.FloatArray([width]))
    points.SetWidthsInterpolation(UsdGeom.Tokens.constant)


def _author_skinned(record: Record, stage: Usd.Stage, root: Sdf.Path, times: np.ndarray) -> None:
    """A skinned record as a UsdSkel skeleton with joints, weights and corrective blend shapes.

    Layout under `root`:
        SkelRoot  Root        xformOp:transform = A_tᵀ (one value when the track is constant)
          Skeleton  Skeleton  joints joint_000 … (flat; with a hierarchy, format 1.5, paths
                              below the parent's: joint_000/joint_006 …), bind = translation
                              by c_j (world), rest = bind relative to the parent
            SkelAnimation  Animation   translations R c_j + τ, rotations q per time code
                                       (with a hierarchy relative to the parent's);
                                       scales 1 (one value); blendShapeWeights per time code
          Mesh  Mesh          points = M' (rest pose with folded ranges), jointIndices and
                              jointWeights (vertex, elementSize K), geomBindTransform = I, one
                              BlendShape per corrective basis (sparse pointIndices where smaller)
    """
    skin = record.skin
    joints = skin_joints(record)
    n_bones, influences = skin.n_bones, skin.influences
    skel_root = UsdSkel.Root.Define(stage, root.AppendChild("Root"))
    matrix = skel_root.AddTransformOp()
    affine = np.asarray(record.affine, np.float64)
    if np.all(affine == affine[:1]):
        matrix.Set(Gf.Matrix4d(affine[0].T.tolist()))
    else:
        for t, time in enumerate(times):
            matrix.Set(Gf.Matrix4d(affine[t].T.tolist()), time)
    lo, hi = skinned_extent(record)
    skel_root.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]).astype(np.float32)))

    names = joints.names()
    skeleton = UsdSkel.Skeleton.Define(stage, skel_root.GetPath().AppendChild("Skeleton"))
    skeleton.CreateJointsAttr(Vt.TokenArray(names))
    bind = np.broadcast_to(np.eye(4), (n_bones, 4, 4)).copy()
    bind[:, 3, :3] = joints.centres  # row vectors: the translation is the last row
    bind_array = Vt.Matrix4dArray.FromNumpy(bind)
    skeleton.CreateBindTransformsAttr(bind_array)  # world space
    if joints.parents is not None:  # rest transforms are local: offsets from the parent
        below = joints.parents >= 0
        bind[below, 3, :3] -= joints.centres[joints.parents[below]]
    skeleton.CreateRestTransformsAttr(Vt.Matrix4dArray.FromNumpy(bind))
    animation = UsdSkel.Animation.Define(stage, skeleton.GetPath().AppendChild("Animation"))
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets(
        [animation.GetPath()]
    )
    animation.CreateJointsAttr(Vt.TokenArray(names))
    translations = animation.CreateTranslationsAttr()
    rotations = animation.CreateRotationsAttr()
    local_rotations, local_translations = joints.local()  # UsdSkel animates local transforms
    tracks = local_translations.astype(np.float32)
    # GfQuatf's memory order is (x, y, z, w): imaginary part first.
    quats = np.ascontiguousarray(local_rotations[..., [1, 2, 3, 0]], dtype=np.float32)
    for t, time in enumerate(times):
        translations.Set(Vt.Vec3fArray.FromNumpy(tracks[t]), time)
        rotations.Set(Vt.QuatfArray.FromNumpy(quats[t]), time)
    animation.CreateScalesAttr(Vt.Vec3hArray.FromNumpy(np.ones((n_bones, 3), np.float16)))

    rest, shapes, weights = _fold_ranges(record)
    extent = np.stack([rest.min(axis=0), rest.max(axis=0)]).astype(np.float32)
    mesh, binding = _author_mesh(
        stage, skel_root, skeleton, rest, record.faces, Vt.Vec3fArray.FromNumpy(extent)
    )
    binding.CreateJointIndicesPrimvar(False, influences).Set(
        Vt.IntArray.FromNumpy(np.ascontiguousarray(skin.indices, dtype=np.int32).reshape(-1))
    )
    binding.CreateJointWeightsPrimvar(False, influences).Set(
        Vt.FloatArray.FromNumpy(np.asarray(skin.weights, np.float32).reshape(-1))
    )
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))
    if shapes:
        _author_blend_shapes(stage, mesh, binding, animation, shapes, weights, times, sparse=True)
