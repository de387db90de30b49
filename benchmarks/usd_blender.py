"""USD playback assets checked by two evaluators: Pixar's UsdSkel.BakeSkinning and Blender 5.0.1.

For every sequence in ../shared/data/anim/ (plus a synthetic clip with shear and non-uniform
scale) this writes the decoded record with `apca.to_usd`, then measures the largest vertex
deviation from the NumPy decoder, as a fraction of the bounding-box diagonal of the decoded
sequence, for: UsdSkel.BakeSkinning, `apca.read_usd_animation` (the re-import path), and Blender
(`bpy.ops.wm.usd_import`, evaluated depsgraph mesh at several frames). It also prints the write
time and the .usdc size against the .apca size.

Blender runs in its own interpreter (bpy==5.0.1 needs Python 3.11 and bundles its own USD), e.g.
    python3.11 -m venv /work/venvs/blender && /work/venvs/blender/bin/pip install bpy==5.0.1
    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/usd_blender.py \\
        --blender-python /work/venvs/blender/bin/python
This file is also the worker that process runs (`--worker`): that mode imports only bpy and NumPy.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(os.environ.get("JAXSIMP_DATA", ROOT / ".." / "shared" / "data"))


def blender_worker(usd_path: str, out_path: str, frames: list[int], fps: float) -> None:
    """Import `usd_path` into an empty Blender scene; save the mesh's vertices at `frames`.

    The vertices are expressed in the space of the imported root prim (Blender turns a Y-up
    stage into Z-up on that root), so they compare directly with the USD stage's coordinates.
    """
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = round(fps), round(fps) / fps
    started = time.perf_counter()
    if bpy.ops.wm.usd_import(filepath=usd_path) != {"FINISHED"}:
        raise RuntimeError(f"Blender could not import {usd_path}")
    import_s = time.perf_counter() - started
    meshes = [ob for ob in bpy.data.objects if ob.type == "MESH"]
    roots = [ob for ob in bpy.data.objects if ob.parent is None]
    if len(meshes) != 1 or len(roots) != 1:
        raise RuntimeError(
            f"expected one mesh and one root, got {[ob.name for ob in bpy.data.objects]}"
        )
    mesh, root = meshes[0], roots[0]
    keys = mesh.data.shape_keys
    armatures = [ob for ob in bpy.data.objects if ob.type == "ARMATURE"]
    deformers = [m for m in mesh.modifiers if m.type == "ARMATURE" and m.object is not None]
    out = []
    for frame in frames:
        scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = mesh.evaluated_get(depsgraph)
        data = evaluated.to_mesh()
        co = np.empty(len(data.vertices) * 3, dtype=np.float32)
        data.vertices.foreach_get("co", co)
        evaluated.to_mesh_clear()
        to_root = np.array(
            root.evaluated_get(depsgraph).matrix_world.inverted() @ evaluated.matrix_world
        )
        co = co.reshape(-1, 3).astype(np.float64)
        out.append(co @ to_root[:3, :3].T + to_root[:3, 3])
    np.savez(
        out_path,
        frames=np.stack(out),
        import_s=import_s,
        shape_keys=0 if keys is None else len(keys.key_blocks) - 1,
        # A skinned asset: the armature's bones, the mesh's vertex groups (one per joint that
        # weighs a vertex) and whether an armature modifier deforms the mesh.
        bones=sum(len(a.data.bones) for a in armatures),
        vertex_groups=len(mesh.vertex_groups),
        armature_modifier=bool(deformers),
        root_matrix=np.array(root.matrix_world),
    )


def _baked(path: pathlib.Path, n_frames: int) -> np.ndarray:
    from pxr import Gf, Usd, UsdGeom, UsdSkel

    stage = Usd.Stage.Open(str(path))
    stage.GetSessionLayer().timeCodesPerSecond = stage.GetTimeCodesPerSecond()
    stage.SetEditTarget(stage.GetSessionLayer())
    root = next(UsdSkel.Root(p) for p in stage.Traverse() if p.IsA(UsdSkel.Root))
    if not UsdSkel.BakeSkinning(root, Gf.Interval(0, n_frames - 1)):
        raise RuntimeError(f"BakeSkinning failed on {path}")
    mesh = next(UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))
    out = np.empty((n_frames, len(mesh.GetPointsAttr().Get()), 3))
    for t in range(n_frames):
        m = np.asarray(mesh.ComputeLocalToWorldTransform(t))
        out[t] = np.asarray(mesh.GetPointsAttr().Get(t), dtype=np.float64) @ m[:3, :3] + m[3, :3]
    return out


def _clips():
    import jaxsimp

    frames, faces = jaxsimp.procedural_animation(n_frames=120, rings=48, segments=32, shear=0.3)
    yield "procedural-shear", frames, faces
    if not (DATA / "anim").is_dir():
        print(f"(no {DATA / 'anim'}: set JAXSIMP_DATA to the shared data folder)")
    for npz in sorted((DATA / "anim").glob("*.npz")):
        with np.load(npz) as data:
            yield npz.stem, data["vertices"], data["faces"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--blender-python",
        default="/work/venvs/blender/bin/python",
        help="interpreter with bpy==5.0.1 (default %(default)s); '' skips Blender",
    )
    parser.add_argument("--fps", type=float, default=24.0, help="frame rate written (default 24)")
    parser.add_argument("--worker", nargs=2, metavar=("USD", "NPZ"), help=argparse.SUPPRESS)
    parser.add_argument("--frames", default="", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        blender_worker(*args.worker, [int(f) for f in args.frames.split(",")], args.fps)
        return
    sys.path[:0] = [str(ROOT), str(ROOT / "codec")]
    import threadpoolctl

    import apca
    import jaxsimp

    threadpoolctl.threadpool_limits(1)
    header = (
        f"{'sequence':<17} {'F':>4} {'V':>5} {'bases':>9} {'KG %':>6} {'shapes':>6} {'write s':>7} "
        f"{'bake/diag':>9} {'reread/diag':>11} {'blender/diag':>12} {'.usdc MB':>8} "
        f"{'.apca MB':>8} {'usdc/apca':>9} {'raw MB':>7}"
    )
    print(header)
    print("-" * len(header))
    worst = {"bake": 0.0, "reread": 0.0, "blender": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        for name, frames, faces in _clips():
            data = apca.encode(frames, faces=faces, fps=args.fps)
            record = apca.decode(data)
            want = apca.decode_frames(record).astype(np.float64)
            diag = jaxsimp.bbox_diagonal(want)
            path = pathlib.Path(tmp) / f"{name}.usdc"
            writes = []
            for _ in range(3):
                started = time.perf_counter()
                apca.to_usd(record, path)
                writes.append(time.perf_counter() - started)
            bake = float(np.abs(_baked(path, record.n_frames) - want).max() / diag)
            reread = float(np.abs(apca.read_usd_animation(path).frames - want).max() / diag)
            blender = float("nan")
            if args.blender_python:
                picks = sorted(
                    {
                        0,
                        1,
                        record.n_frames // 3,
                        record.n_frames // 2,
                        (2 * record.n_frames) // 3,
                        record.n_frames - 1,
                    }
                )
                out = pathlib.Path(tmp) / f"{name}.blender.npz"
                subprocess.run(
                    [
                        args.blender_python,
                        __file__,
                        "--worker",
                        str(path),
                        str(out),
                        "--fps",
                        str(args.fps),
                        "--frames",
                        ",".join(map(str, picks)),
                    ],
                    check=True,
                    capture_output=True,
                )
                with np.load(out) as got:
                    blender = float(np.abs(got["frames"] - want[picks]).max() / diag)
            for key, value in (("bake", bake), ("reread", reread), ("blender", blender)):
                worst[key] = max(worst[key], value)
            usdc = path.stat().st_size
            shapes = sum(int((np.ptp(c, axis=0) > 0).sum()) for c in record.coeffs if c.size)
            bases = ",".join(map(str, record.n_bases))
            kg = jaxsimp.kg_error(frames, want)
            raw = want.shape[0] * want.shape[1] * 12
            print(
                f"{name:<17} {record.n_frames:>4} {record.n_vertices:>5} {bases:>9} {kg:>6.3f} "
                f"{shapes:>6} {statistics.median(writes):>7.3f} {bake:>9.2e} {reread:>11.2e} "
                f"{blender:>12.2e} {usdc / 1e6:>8.2f} {len(data) / 1e6:>8.3f} "
                f"{usdc / len(data):>9.1f} {raw / 1e6:>7.2f}"
            )
    print(
        "write s: median of 3 apca.to_usd calls; "
        "deviations: max |x - NumPy decoder| / bbox diagonal of the decoded clip;"
    )
    print(
        "KG: of the .apca against the input (the USD adds nothing to it); raw: float32 F*V*12 bytes"
    )
    print("worst: " + json.dumps({k: float(f"{v:.3g}") for k, v in worst.items()}))


if __name__ == "__main__":
    main()
