"""`apca encode X.usdc --skin keep` against decomposing the same stage's baked frames.

A clip of ../shared/data/anim/ is decomposed (jaxsimp.skin_decompose, B bones, K = 4) and written
as a pure linear-blend-skinning UsdSkel asset (apca.to_usd of a skinned record with no corrective
shape); that stage is then encoded by the CLI (one subprocess each: imports and JAX compile
counted) with its own skeleton kept (--skin keep), with B bones decomposed again (--skin B), and
with blend shapes (--no-skin), at each --kg. Prints a table and writes it to --out.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/usd_skin_keep.py --clip pdance \\
        --bones 24 --kg 0.5 0.1 --out benchmarks/results/usd_skin_keep.txt

--clip biped takes the procedural biped (`jaxsimp.internal.skinned_character`) with its
ground-truth skin and joint hierarchy instead of a decomposition: the stage then has a joint tree
(format 1.5's hierarchy, kept by --skin keep); --skin B is skipped there.
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

import apca
import jaxsimp

DATA = pathlib.Path(__file__).parents[1] / ".." / "shared" / "data" / "anim"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clip", default="pdance")
    p.add_argument("--bones", type=int, default=24)
    p.add_argument("--kg", type=float, nargs="+", default=[0.5, 0.1])
    p.add_argument("--out", type=pathlib.Path)
    args = p.parse_args()
    from apca._assets import matrix_quaternions

    parents = pivots = None
    if args.clip == "biped":
        from jaxsimp.internal import skinned_character

        s = skinned_character()
        frames, faces, t_fit = s.frames, s.faces, 0.0
        parents, pivots = s.parents, np.asarray(s.joints, np.float64)
        args.bones = s.rotations.shape[1]
    else:
        clip = np.load(DATA / f"{args.clip}.npz")
        frames, faces = clip["vertices"].astype(np.float32), clip["faces"].astype(np.int32)
        t0 = time.perf_counter()
        s = jaxsimp.skin_decompose(frames, faces=faces, n_bones=args.bones, influences=4)
        t_fit = time.perf_counter() - t0
    f, v = frames.shape[:2]
    record = apca.Record(
        mean=np.asarray(s.rest, np.float64),
        bases=(np.zeros((0, v)),) * 3,
        coeffs=(np.zeros((f, 0)),) * 3,
        affine=np.broadcast_to(np.eye(4), (f, 4, 4)).copy(),
        faces=faces,
        fps=24.0,
        skin=apca.Skin(
            indices=np.asarray(s.indices, np.int32),
            weights=np.asarray(s.weights, np.float64),
            rotations=matrix_quaternions(np.asarray(s.rotations, np.float64)),
            translations=np.asarray(s.translations, np.float64),
            parents=parents,
            pivots=pivots,
        ),
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        stage = pathlib.Path(tmp) / f"{args.clip}.usdc"
        apca.to_usd(record, stage)
        baked = apca.read_usd_animation(stage).frames
        lbs_kg = jaxsimp.animation_errors(frames, baked)["kg"]
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        for kg in args.kg:
            modes = [["--skin", "keep"], ["--skin", str(args.bones)], ["--no-skin"]]
            for mode in modes if args.clip != "biped" else modes[::2]:
                out, report = pathlib.Path(tmp) / "x.apca", pathlib.Path(tmp) / "r.json"
                argv = [sys.executable, "-m", "apca", "encode", str(stage), "-o", str(out)]
                argv += ["--kg", str(kg), *mode, "--report", str(report)]
                t0 = time.perf_counter()
                subprocess.run(argv, check=True, env=env, capture_output=True)
                wall = time.perf_counter() - t0
                r = json.loads(report.read_text())
                bones = r["skin"]["B"] if r["skin"] else 0
                rows.append(
                    f"{kg:5.2f}  {' '.join(mode):12s} {r['bytes']:9d} {r['bpvf']:7.3f} {bones:5d} "
                    f"{r['errors_percent']['kg']:8.4f} {r['seconds']['encode']:9.1f} {wall:8.1f}"
                )
                print(rows[-1], flush=True)
    head = [
        f"usd_skin_keep: {args.clip} ({f}×{v}) "
        + ("with its ground-truth skin and joint tree, " if parents is not None else "decomposed ")
        + f"with {args.bones} bones, K = 4 "
        f"({t_fit:.1f} s, compile included; the LBS stage is KG {lbs_kg:.3f} % from the clip), "
        "written as a UsdSkel .usdc (no corrective shapes) and encoded by `apca encode` from that "
        "stage; KG against the stage's baked frames; encode = the CLI's encode seconds (search, "
        "decomposition included), wall = the whole subprocess (imports, USD read, JAX compile); "
        "1 BLAS thread, 2 cores shared with other jobs: times are indicative",
        "",
        "   KG  mode             bytes    bpvf bones   KG got  encode s   wall s",
    ]
    text = "\n".join(head + rows) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
