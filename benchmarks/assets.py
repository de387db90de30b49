"""Playback assets that stay small (issue 14): skinned UsdSkel and glTF beside blend shapes.

For a procedural skinned character (`jaxsimp.internal.skinned_character`, its ground-truth skin)
and every sequence in ../shared/data/anim/ this builds two records of the same clip:
- blend shapes: `apca.decode(apca.encode(frames))` at the default KG (0.5 %), today's asset;
- skinned: `jaxsimp.skin_decompose` (B bones, K = 4) plus per-axis PCA corrective shapes in rest
  space, as few as bring its KG to ≤ 0.5 % (the float record an .apca 1.4 skinned file would hold,
  before quantisation: assets store float32, so quantising would not change their size),
and writes each with `apca.to_usd` (.usdc) and `apca.to_gltf` (.glb). It prints the sizes, the
skinned/blend-shape .usdc ratio (target ≤ 0.3), and the largest vertex deviation from the NumPy
decoder as a fraction of the bbox diagonal for UsdSkel.BakeSkinning, `apca.read_usd_animation`,
Blender 5.0.1 (`bpy.ops.wm.usd_import` of the skinned .usdc: its armature, vertex groups and
evaluated mesh) and three.js (GLTFLoader in headless Chromium, CPU skinning of the .glb), and the
Khronos validator's error count on both .glb files.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/assets.py \\
        --blender-python /work/venvs/blender/bin/python | tee benchmarks/results/assets.txt
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = pathlib.Path(os.environ.get("JAXSIMP_DATA", ROOT / ".." / "shared" / "data"))
JS = ROOT / "codec" / "js"
CHROMIUM = pathlib.Path("/usr/bin/chromium")


def _clips(names: list[str]):
    """(name, frames, faces, ground truth or None) in the order named (default: all)."""
    from jaxsimp.internal import skinned_character

    names = names or ["character"] + sorted(p.stem for p in (DATA / "anim").glob("*.npz"))
    for name in names:
        if name == "character":
            c = skinned_character(n_frames=60)
            yield name, c.frames, c.faces, c
            continue
        with np.load(DATA / "anim" / f"{name}.npz") as data:
            yield name, data["vertices"], data["faces"], None


def _record(rest, indices, weights, rotations, translations, faces, fps, extra=None):
    import apca
    from apca._assets import matrix_quaternions

    n_frames, n_vertices = len(rotations), len(rest)
    mean, bases, coeffs = np.asarray(rest, np.float64), [], []
    for a in range(3):
        bases.append(np.zeros((0, n_vertices)) if extra is None else extra[1][a])
        coeffs.append(np.zeros((n_frames, 0)) if extra is None else extra[2][a])
    if extra is not None:
        mean = extra[0]
    return apca.Record(
        mean=mean,
        bases=tuple(bases),
        coeffs=tuple(coeffs),
        affine=np.broadcast_to(np.eye(4), (n_frames, 4, 4)).copy(),
        faces=np.asarray(faces, np.int32),
        fps=fps,
        skin=apca.Skin(
            indices=np.asarray(indices, np.int32),
            weights=np.asarray(weights, np.float64),
            rotations=matrix_quaternions(np.asarray(rotations, np.float64)),
            translations=np.asarray(translations, np.float64),
        ),
    )


def _corrected(frames, skinned, target_kg):
    """The skinned record plus the fewest per-axis PCA corrective shapes (rest space, before
    skinning) that bring its KG to ≤ target_kg; returns (record, KG %, shapes)."""
    import apca
    import jaxsimp

    skin = skinned.skin
    rest = np.asarray(skinned.mean, np.float64)
    rot = apca.quaternion_matrices(skin.rotations)
    w = skin.weights[..., None, None]
    d = np.empty(frames.shape)
    for t in range(len(frames)):
        blend = (w * rot[t][skin.indices]).sum(axis=1)  # [V, 3, 3]
        shift = (skin.weights[..., None] * skin.translations[t][skin.indices]).sum(axis=1)
        # The rest-space shape that this frame's blended transform carries onto the input.
        d[t] = np.linalg.solve(blend, (frames[t] - shift)[..., None])[..., 0] - rest
    centre = d.mean(axis=0)
    svd = [np.linalg.svd(d[:, :, a] - centre[:, a], full_matrices=False) for a in range(3)]
    order = sorted(
        ((float(s), a, i) for a, (_, sv, _) in enumerate(svd) for i, s in enumerate(sv)),
        reverse=True,
    )

    def build(n):
        k = [sum(1 for _, a, _ in order[:n] if a == axis) for axis in range(3)]
        bases = tuple(svd[a][2][: k[a]] for a in range(3))
        coeffs = tuple(svd[a][0][:, : k[a]] * svd[a][1][: k[a]] for a in range(3))
        record = dataclasses.replace(skinned, mean=rest + centre, bases=bases, coeffs=coeffs)
        return record, jaxsimp.kg_error(frames, apca.decode_frames(record))

    kg0 = jaxsimp.kg_error(frames, apca.decode_frames(skinned))
    if kg0 <= target_kg:
        return skinned, kg0, 0
    lo, hi = 0, 1
    while True:  # doubling, then bisection: KG falls as shapes are added
        record, kg = build(hi)
        if kg <= target_kg or hi >= len(order):
            break
        lo, hi = hi, min(2 * hi, len(order))
    best = (record, kg, hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        record, kg = build(mid)
        if kg <= target_kg:
            hi, best = mid, (record, kg, mid)
        else:
            lo = mid
    return best


def _sparse_shapes(path: pathlib.Path) -> int:
    """Blend shapes of the asset written with sparse pointIndices."""
    from pxr import Usd, UsdSkel

    stage = Usd.Stage.Open(str(path))
    return sum(
        1
        for p in stage.Traverse()
        if p.IsA(UsdSkel.BlendShape) and UsdSkel.BlendShape(p).GetPointIndicesAttr().HasValue()
    )


def _validator_errors(node: str | None, path: pathlib.Path) -> str:
    if node is None or not (JS / "node_modules" / "gltf-validator").is_dir():
        return "n/a"
    run = subprocess.run(
        [node, str(JS / "validate_gltf.mjs"), str(path)], capture_output=True, text=True
    )
    report = json.loads(run.stdout)
    return f"{report['errors']}/{report['warnings']}"


def _three(node: str | None, path: pathlib.Path, frames: list[int], tmp: pathlib.Path):
    """Vertex positions three.js gives at `frames` (check_gltf.mjs), or None without Chromium."""
    if node is None or not CHROMIUM.exists() or not (JS / "node_modules" / "three").is_dir():
        return None
    sys.path.insert(0, str(ROOT / "tests"))
    from test_js import _serve

    site = tmp / "site"
    shutil.rmtree(site, ignore_errors=True)
    (site / "browser").mkdir(parents=True)
    (site / "node_modules").symlink_to(JS / "node_modules")
    shutil.copy(JS / "browser" / "gltf.html", site / "browser")
    shutil.copy(path, site / "browser" / "asset.glb")
    out = tmp / "three.json"
    with _serve(site) as base:
        url = f"{base}/browser/gltf.html?file=asset.glb&frames={','.join(map(str, frames))}"
        run = subprocess.run(
            [node, str(JS / "browser" / "check_gltf.mjs"), "--url", url, "--out", str(out)],
            capture_output=True,
            text=True,
            timeout=600,
        )
    if run.returncode:
        raise RuntimeError(run.stderr)
    result = json.loads(out.read_text())
    return np.stack([np.asarray(result["positions"][str(t)]).reshape(-1, 3) for t in frames])


def _blender(python: str, path: pathlib.Path, frames: list[int], fps: float, tmp: pathlib.Path):
    out = tmp / "blender.npz"
    subprocess.run(
        [python, str(ROOT / "benchmarks" / "usd_blender.py"), "--worker", str(path), str(out)]
        + ["--fps", str(fps), "--frames", ",".join(map(str, frames))],
        check=True,
        capture_output=True,
    )
    with np.load(out) as got:
        return (
            got["frames"],
            int(got["bones"]),
            int(got["vertex_groups"]),
            bool(got["armature_modifier"]),
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--blender-python",
        default="/work/venvs/blender/bin/python",
        help="interpreter with bpy==5.0.1 (default %(default)s); '' skips Blender",
    )
    parser.add_argument(
        "--bones",
        default="24",
        help="bones B: N for every clip and CLIP=N for one, comma-separated (default 24), e.g. "
        "24,chickenCrossing=40",
    )
    parser.add_argument("--kg", type=float, default=0.5, help="KG target in %% (default 0.5)")
    parser.add_argument("--fps", type=float, default=24.0, help="frame rate (default 24)")
    parser.add_argument("clips", nargs="*", help="clip names (default: character and all data)")
    args = parser.parse_args()
    sys.path[:0] = [str(ROOT), str(ROOT / "codec"), str(ROOT / "benchmarks")]
    import threadpoolctl
    from usd_blender import _baked

    import apca
    import jaxsimp

    threadpoolctl.threadpool_limits(1)
    bone_counts = {"": 24}
    for part in args.bones.split(","):
        clip, _, count = part.rpartition("=")
        bone_counts[clip] = int(count)
    node = shutil.which("node")
    blender = (
        args.blender_python if args.blender_python and os.path.exists(args.blender_python) else ""
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = pathlib.Path(tmp_name)
        for name, frames, faces, truth in _clips(args.clips):
            frames = np.asarray(frames, np.float64)
            data = apca.encode(frames, faces=faces, fps=args.fps)
            blend = apca.decode(data)
            started = time.perf_counter()
            if truth is not None:
                source = "truth"
                skinned = _record(
                    truth.rest, truth.indices, truth.weights, truth.rotations,
                    truth.translations, faces, args.fps,
                )  # fmt: skip
            else:
                n_bones = bone_counts.get(name, bone_counts[""])
                source = f"ssdr{n_bones}"
                sk = jaxsimp.skin_decompose(frames, faces=faces, n_bones=n_bones, influences=4)
                skinned = _record(
                    sk.rest, sk.indices, sk.weights, sk.rotations, sk.translations, faces,
                    args.fps,
                )  # fmt: skip
            fit_s = time.perf_counter() - started
            skinned, kg_skin, n_shapes = _corrected(frames, skinned, args.kg)
            want = apca.decode_frames(skinned).astype(np.float64)
            diag = jaxsimp.bbox_diagonal(want)
            sizes = {}
            for tag, record in (("blend", blend), ("skin", skinned)):
                apca.to_usd(record, tmp / f"{tag}.usdc")
                apca.to_gltf(record, tmp / f"{tag}.glb")
                sizes[tag] = (
                    (tmp / f"{tag}.usdc").stat().st_size,
                    (tmp / f"{tag}.glb").stat().st_size,
                )
            usdc = tmp / "skin.usdc"
            sparse = _sparse_shapes(usdc)
            bake = float(np.abs(_baked(usdc, skinned.n_frames) - want).max() / diag)
            reread = float(np.abs(apca.read_usd_animation(usdc).frames - want).max() / diag)
            n = skinned.n_frames
            picks = sorted({0, 1, n // 3, n // 2, (2 * n) // 3, n - 1})
            bl, bones, groups, deforms = float("nan"), 0, 0, False
            if blender:
                got, bones, groups, deforms = _blender(blender, usdc, picks, args.fps, tmp)
                bl = float(np.abs(got - want[picks]).max() / diag)
            three = _three(node, tmp / "skin.glb", picks[:3], tmp)
            th = (
                float("nan")
                if three is None
                else float(np.abs(three - want[picks[:3]]).max() / diag)
            )
            rows.append(
                dict(
                    clip=name,
                    F=n,
                    V=skinned.n_vertices,
                    source=source,
                    fit_s=fit_s,
                    kg_blend=jaxsimp.kg_error(frames, apca.decode_frames(blend)),
                    kg_skin=kg_skin,
                    shapes=f"{n_shapes}/{sparse}",
                    apca=len(data),
                    blend_usdc=sizes["blend"][0],
                    skin_usdc=sizes["skin"][0],
                    blend_glb=sizes["blend"][1],
                    skin_glb=sizes["skin"][1],
                    bake=bake,
                    reread=reread,
                    blender=bl,
                    bones=bones,
                    groups=groups,
                    deforms=deforms,
                    three=th,
                    valid=f"{_validator_errors(node, tmp / 'blend.glb')} "
                    f"{_validator_errors(node, tmp / 'skin.glb')}",
                )  # fmt: skip
            )
            _print(rows[-1:], header=len(rows) == 1)
    print(
        "KG %: against the input (blend: the .apca at the default target; skin: skin_decompose "
        "+ corrective shapes); shapes: corrective blend shapes / of them sparse; sizes in kB;"
    )
    print(
        "ratio: skinned .usdc / blend-shape .usdc (target <= 0.3); deviations: max |x - NumPy "
        "decoder of the skinned record| / bbox diagonal (BakeSkinning, re-import, Blender 5.0.1 "
        "at 6 frames, three.js at 3 frames; targets 1e-5 and 1e-4);"
    )
    print(
        "Blender: bones of the imported armature / vertex groups / armature modifier; "
        "validator: errors/warnings on blend.glb and skin.glb; fit s: skin_decompose (loaded "
        "2-core machine, compile included)"
    )


def _print(rows, *, header):
    cols = (
        f"{'clip':<16} {'F':>4} {'V':>5} {'skin':>7} {'fit s':>6} {'KG bs':>6} {'KG sk':>6} "
        f"{'shapes':>6} {'.apca':>7} {'bs.usdc':>8} {'sk.usdc':>8} {'ratio':>6} {'bs.glb':>8} "
        f"{'sk.glb':>8} {'bake':>8} {'reread':>8} {'blender':>8} {'bones/vg/mod':>12} "
        f"{'three':>8} {'validator':>9}"
    )
    if header:
        print(cols)
        print("-" * len(cols))
    for r in rows:
        blender = f"{r['bones']}/{r['groups']}/{int(r['deforms'])}"
        print(
            f"{r['clip']:<16} {r['F']:>4} {r['V']:>5} {r['source']:>7} {r['fit_s']:>6.1f} "
            f"{r['kg_blend']:>6.3f} {r['kg_skin']:>6.3f} {r['shapes']:>6} {r['apca'] / 1e3:>7.1f} "
            f"{r['blend_usdc'] / 1e3:>8.1f} {r['skin_usdc'] / 1e3:>8.1f} "
            f"{r['skin_usdc'] / r['blend_usdc']:>6.3f} {r['blend_glb'] / 1e3:>8.1f} "
            f"{r['skin_glb'] / 1e3:>8.1f} {r['bake']:>8.1e} {r['reread']:>8.1e} "
            f"{r['blender']:>8.1e} {blender:>12} "
            f"{r['three']:>8.1e} {r['valid']:>9}",
            flush=True,
        )


if __name__ == "__main__":
    main()
