"""Skinning decomposition: `jaxsimp.skin_decompose` against Dem Bones (py-dem-bones), issue 14.

    OPENBLAS_NUM_THREADS=1 python benchmarks/skinning.py [--data ../shared/data/anim]
        [--clips chickenCrossing,horse-gallop,pcow,pdance,character] [--bones 24,30]
        [--plan clip:B,...] [--iterations 20] [--sweeps 1] [--repeat 2]
        [--out benchmarks/results/skinning.txt]

Per clip (every .npz of --data, plus `jaxsimp.internal.skinned_character()`: a 400-vertex,
60-frame, 20-joint biped baked with linear blend skinning, also fitted at its true 20 bones)
and bone count B: both methods get frame 0 as the rest pose, the faces (Laplacian weight
smoothing, weightsSmooth = 1e-4, step 1), K = 4 influences, the same outer iterations, 10
initial clustering rounds, and the same transform sweeps per iteration (Dem Bones'
nTransIters = our transform_sweeps) and one weight solve per iteration (nWeightsIters = 1).
Errors of the reconstructed frames (`jaxsimp.kg_error`, `vertex_errors`: RMS and max in % of
the bbox diagonal); fit time = best of --repeat runs after a first call, whose extra time is
reported as compile (our jit; Dem Bones has none). Runs alternate ours / Dem Bones so that the
load of a shared machine falls on both. Dem Bones (C++ with OpenMP) gets OMP_NUM_THREADS=1,
like our one-threaded XLA CPU (the environment is set before either library loads).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
)

import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "codec")]

import jaxsimp  # noqa: E402
from jaxsimp import internal  # noqa: E402

SMOOTH = 1e-4
INIT_ITERS = 10


def ours(frames, faces, n_bones, iterations, sweeps):
    s = jaxsimp.skin_decompose(
        frames,
        faces=faces,
        n_bones=n_bones,
        influences=4,
        iterations=iterations,
        smoothness=SMOOTH,
        init_iterations=INIT_ITERS,
        transform_sweeps=sweeps,
    )
    return np.asarray(jaxsimp.skin_frames(s), np.float64), s


def dem_bones(frames, faces, n_bones, iterations, sweeps):
    from py_dem_bones import _py_dem_bones as native

    n_frames, n_vertices = frames.shape[:2]
    d = native.DemBonesExt()
    d.nIters, d.nInitIters, d.nTransIters, d.nWeightsIters = iterations, INIT_ITERS, sweeps, 1
    d.nnz, d.weightsSmooth, d.weightsSmoothStep = 4, SMOOTH, 1.0
    d.nB, d.nV, d.nF, d.nS = n_bones, n_vertices, n_frames, 1
    d.fStart = np.array([0, n_frames], np.int32)
    d.subjectID = np.zeros(n_frames, np.int32)
    d.u = frames[0].T.astype(np.float64)
    d.v = frames.transpose(0, 2, 1).reshape(3 * n_frames, n_vertices).astype(np.float64)
    d.fv = faces.tolist()
    d.compute()
    b = d.nB
    m = d.m.reshape(n_frames, 4, b, 4).transpose(0, 2, 1, 3)  # [F, B, 4, 4] column vectors
    w = np.asarray(d.get_weights())  # [B, V]
    rest = np.concatenate([frames[0], np.ones((n_vertices, 1))], 1).astype(np.float64)
    rec = np.einsum("bv,fbij,vj->fvi", w, m[:, :, :3], rest)
    return rec, (w > 0).sum(0).max()


def timed(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=pathlib.Path, default=ROOT.parent / "shared" / "data" / "anim")
    ap.add_argument("--clips", default="chickenCrossing,horse-gallop,pcow,pdance,character")
    ap.add_argument("--bones", default="24,30")
    ap.add_argument(
        "--plan",
        default=None,
        help="clip:B pairs instead of every clip × --bones, e.g. pdance:24,horse-gallop:30",
    )
    ap.add_argument("--iterations", type=int, default=20)
    ap.add_argument("--sweeps", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", type=pathlib.Path, default=None)
    args = ap.parse_args()

    plan = None
    if args.plan:
        plan = [(c, int(b)) for c, b in (item.split(":") for item in args.plan.split(","))]
        args.clips = ",".join(dict.fromkeys(c for c, _ in plan))
    clips = {}
    for name in args.clips.split(","):
        if name == "character":
            c = internal.skinned_character()
            clips["character"] = (c.frames, c.faces, [len(c.names)])
        else:
            z = np.load(args.data / f"{name}.npz")
            clips[name] = (z["vertices"], z["faces"], [])
    bones = [int(b) for b in args.bones.split(",")]
    lines = []
    head = (
        f"{'clip':16s} {'F×V':>9s} {'B':>3s} | {'KG ours':>8s} {'KG DB':>8s} {'ratio':>6s} | "
        f"{'max ours':>8s} {'max DB':>8s} | {'fit ours':>8s} {'compile':>8s} {'fit DB':>8s} "
        f"{'ratio':>6s}"
    )
    lines += [head, "-" * len(head)]
    print(head, flush=True)
    for name, (frames, faces, extra) in clips.items():
        counts = sorted(set(bones + extra)) if plan is None else [b for c, b in plan if c == name]
        for b in counts:
            first, (rec, skin) = timed(ours, frames, faces, b, args.iterations, args.sweeps)
            ours_t, db_t = [], []
            for _ in range(args.repeat):
                ours_t.append(timed(ours, frames, faces, b, args.iterations, args.sweeps)[0])
                t, (db_rec, nnz) = timed(dem_bones, frames, faces, b, args.iterations, args.sweeps)
                db_t.append(t)
            kg, db_kg = jaxsimp.kg_error(frames, rec), jaxsimp.kg_error(frames, db_rec)
            mx = jaxsimp.vertex_errors(frames, rec)["max"]
            db_mx = jaxsimp.vertex_errors(frames, db_rec)["max"]
            fit, dbf = min(ours_t), min(db_t)
            row = (
                f"{name:16s} {frames.shape[0] * frames.shape[1]:9d} {b:3d} | {kg:8.3f} "
                f"{db_kg:8.3f} {kg / db_kg:6.2f} | {mx:8.3f} {db_mx:8.3f} | {fit:8.2f} "
                f"{max(first - fit, 0.0):8.2f} {dbf:8.2f} {fit / dbf:6.2f}"
            )
            print(row, flush=True)
            lines.append(row)
    load = os.getloadavg()
    note = (
        f"skinning: K = 4, {args.iterations} iterations, {INIT_ITERS} init rounds, "
        f"{args.sweeps} transform sweeps + 1 weight solve per iteration (both), weightsSmooth "
        f"{SMOOTH}, best of {args.repeat}; KG and max error (% of bbox diagonal) of the "
        f"reconstructed frames; times in s; ratio = ours / Dem Bones; 1 BLAS/OMP/XLA thread; "
        f"machine shared with other jobs (2 cores, load average {load[0]:.1f} at the end)"
    )
    text = note + "\n\n" + "\n".join(lines) + "\n"
    print("\n" + note)
    if args.out:
        args.out.write_text(text)


if __name__ == "__main__":
    main()
