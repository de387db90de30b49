"""Writing reconstructed meshes: PLY and OBJ (the writers of `_points`, vertices kept in
their precision), GLB through trimesh, and levels of detail as one USD file whose variant set
`lod` holds one mesh per level (thesis 4.1.8). trimesh and USD load only when a GLB or USD
file is written: each takes a second or more to import.

USD layout: defaultPrim `/LOD` (Xform) carries the variant set `lod` with variants `lod0`
(finest) … `lodN`; inside every variant the same prim `/LOD/mesh` (UsdGeom.Mesh) gets that
level's points, face counts and indices, extent and `jaxsimp:level` / `jaxsimp:error`
attributes. A USD user switches levels with the variant selection; `lod0` is selected by
default. Faces are counter-clockwise seen from outside (USD's rightHanded orientation).
"""

from __future__ import annotations

import os
import pathlib

import numpy as np

from .._mesh._topology import Mesh
from ._files import atomic_path, export_usd_layer
from ._points import write_obj, write_ply

MESH_SUFFIXES = (".ply", ".obj", ".glb")
VARIANT_SET = "lod"


def write_mesh(path: str | os.PathLike, mesh: Mesh) -> None:
    """Write `mesh` as .ply (binary), .obj or .glb, chosen by the suffix of `path`."""
    p = pathlib.Path(path)
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"mesh path must end in one of {MESH_SUFFIXES}, got {str(path)!r}")
    vertices = np.asarray(mesh.vertices)
    vertices = vertices if vertices.dtype == np.float64 else vertices.astype(np.float32)
    faces = np.asarray(mesh.faces, dtype=np.int32)
    with atomic_path(p, suffix=p.suffix) as tmp:
        if p.suffix.lower() == ".glb":
            import trimesh  # glTF binary only: 1-2 s to import

            trimesh.Trimesh(vertices, faces, process=False).export(tmp)
        elif p.suffix.lower() == ".ply":
            write_ply(tmp, vertices, None, faces)
        else:
            write_obj(tmp, vertices, None, faces)


def write_lod_usd(
    path: str | os.PathLike,
    levels: list[Mesh],
    *,
    errors: list[float] | None = None,
    up_axis: str = "Y",
    meters_per_unit: float = 1.0,
) -> None:
    """Write `levels` (finest first) as variants lod0 … of the variant set `lod` (see the
    module docstring). errors: per-level error to record (e.g. Metro RMS / diagonal), or None.
    up_axis: "Y" or "Z". meters_per_unit: e.g. 1.0 for the bunny (metres)."""
    if not levels:
        raise ValueError("levels is empty")
    if errors is not None and len(errors) != len(levels):
        raise ValueError(f"errors has {len(errors)} entries for {len(levels)} levels")
    if up_axis not in ("Y", "Z"):
        raise ValueError(f"up_axis must be 'Y' or 'Z', got {up_axis!r}")
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y if up_axis == "Y" else UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, meters_per_unit)
    root = UsdGeom.Xform.Define(stage, "/LOD").GetPrim()
    stage.SetDefaultPrim(root)
    variants = root.GetVariantSets().AddVariantSet(VARIANT_SET)
    for level, mesh in enumerate(levels):
        name = f"lod{level}"
        variants.AddVariant(name)
        variants.SetVariantSelection(name)
        with variants.GetVariantEditContext():
            _define_mesh(stage, mesh, level, None if errors is None else errors[level])
    variants.SetVariantSelection("lod0")
    export_usd_layer(stage.GetRootLayer(), path)


def _define_mesh(stage, mesh: Mesh, level: int, error: float | None) -> None:
    from pxr import Gf, Sdf, UsdGeom, Vt

    points = np.ascontiguousarray(mesh.vertices, dtype=np.float32)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int32)
    geom = UsdGeom.Mesh.Define(stage, "/LOD/mesh")
    geom.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    geom.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, dtype=np.int32)))
    geom.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.reshape(-1)))
    geom.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    lo, hi = points.min(axis=0), points.max(axis=0)
    geom.CreateExtentAttr(Vt.Vec3fArray([Gf.Vec3f(*map(float, lo)), Gf.Vec3f(*map(float, hi))]))
    prim = geom.GetPrim()
    prim.CreateAttribute("jaxsimp:level", Sdf.ValueTypeNames.Int).Set(level)
    if error is not None:
        prim.CreateAttribute("jaxsimp:error", Sdf.ValueTypeNames.Double).Set(float(error))


def read_lod_usd(path: str | os.PathLike) -> dict[str, Mesh]:
    """The meshes of every variant of `lod` in a file written by `write_lod_usd`, by name."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    root = stage.GetDefaultPrim()
    variants = root.GetVariantSets().GetVariantSet(VARIANT_SET)
    out = {}
    for name in sorted(variants.GetVariantNames(), key=lambda n: int(n[3:])):
        variants.SetVariantSelection(name)
        geom = UsdGeom.Mesh(stage.GetPrimAtPath(root.GetPath().AppendChild("mesh")))
        points = np.asarray(geom.GetPointsAttr().Get(), dtype=np.float32)
        faces = np.asarray(geom.GetFaceVertexIndicesAttr().Get(), dtype=np.int32).reshape(-1, 3)
        out[name] = Mesh(vertices=points, faces=faces)
    return out
