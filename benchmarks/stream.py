"""Streaming encode (apca.encode_chunks) against the in-memory encoder (apca.encode).

Table 1: per input and KG target, for each mode: bytes, bpvf, KG of the decoded file, encode
time, passes over the input, and the peak RSS of a child process that only reads and encodes
(/usr/bin/time -v). Inputs: chickenCrossing and longer clips made from it (ping-pong repeats
with a slow drift and 1e-5-diagonal noise, so no two frames repeat), written as uncompressed
.npz to a temporary folder and streamed from there in chunks of 64 frames.
Table 2: accuracy of the streaming PCA (randomized subspace iteration, rank 96 + 8) against
NumPy's exact SVD of each axis: largest relative error of the leading singular values, and the
residual energy of the projection onto the leading k rows against the optimal one.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/stream.py [--data DIR]
        [--repeats 1 5 10] [--memory-max 5] [--targets 0.5 0.1]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path[:0] = [
    str(pathlib.Path(__file__).parents[1]),
    str(pathlib.Path(__file__).parents[1] / "codec"),
]

import numpy as np  # noqa: E402

import apca  # noqa: E402
from apca import _analysis, _streaming  # noqa: E402

CHUNK = 64


def long_clip(x: np.ndarray, repeats: int, seed: int = 0) -> np.ndarray:
    """`repeats` × F frames: the clip forwards, backwards, forwards ..., drifting slowly, plus
    noise.
    """
    if repeats == 1:
        return x
    diag = float(np.linalg.norm(x.reshape(-1, 3).max(0) - x.reshape(-1, 3).min(0)))
    rng = np.random.default_rng(seed)
    out = np.concatenate([x if r % 2 == 0 else x[::-1] for r in range(repeats)])
    t = np.arange(len(out)) / len(out)
    out += (0.2 * diag * np.stack([np.sin(2 * np.pi * t), t, 0 * t], 1))[:, None, :].astype(
        np.float32
    )
    out += rng.normal(0, 1e-5 * diag, out.shape).astype(np.float32)
    return out


def child(mode: str, path: str, kg: float, out: str) -> None:
    """Read and encode only (so that its peak RSS is the encoder's); the parent checks the file."""
    passes: set[str] = set()
    t0 = time.perf_counter()
    if mode == "memory":
        anim = apca.read_animation(path)
        data = apca.encode(anim.frames, faces=anim.faces, kg=kg)
    elif mode == "stream":
        head = apca.read_animation_header(path)
        data = apca.encode_chunks(
            lambda: apca.iter_animation_chunks(path, CHUNK),
            n_frames=head.n_frames,
            faces=head.faces,
            kg=kg,
            progress=lambda name, done, total: passes.add(name),
        )
    else:  # "import": the interpreter, NumPy, JAX and apca alone
        data = b""
    secs = time.perf_counter() - t0
    pathlib.Path(out).write_bytes(data)
    print("RESULT " + json.dumps({"secs": secs, "passes": len(passes)}))


def run_child(mode: str, path: pathlib.Path, kg: float) -> dict:
    out = path.with_suffix(f".{mode}.apca")
    proc = subprocess.run(
        [
            "/usr/bin/time",
            "-v",
            sys.executable,
            __file__,
            "--child",
            mode,
            str(path),
            str(kg),
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    res = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if not res:
        raise RuntimeError(f"{mode} {path}: {proc.stderr.strip()[-2000:]}")
    rss = [ln for ln in proc.stderr.splitlines() if "Maximum resident set size" in ln]
    result = dict(
        json.loads(res[0][7:]), rss_mb=int(rss[0].split(":")[1]) / 1024 if rss else float("nan")
    )
    data = out.read_bytes()
    out.unlink()
    if mode != "import":
        # Verified here, in chunks, with the decoder: KG of the file as written.
        result.update(
            bytes=len(data),
            bpvf=apca.info(data)["bpvf"],
            kg=apca.streamed_errors(apca.iter_animation_chunks(path, CHUNK), apca.decode(data))[
                "kg"
            ],
            hash=hashlib.sha256(data).hexdigest(),
        )
    return result


def table(data: pathlib.Path, repeats, memory_max: int, targets) -> None:
    src = np.load(data / "chickenCrossing.npz")
    x, faces = src["vertices"].astype(np.float32), src["faces"]
    with tempfile.TemporaryDirectory(prefix="apca_stream_") as tmp:
        base = run_child("import", pathlib.Path(tmp) / "none.npz", 0.0)["rss_mb"]
        print(
            f"### streaming vs in-memory encode (chunks of {CHUNK} frames); "
            "peak RSS of a child that only reads and encodes, "
            f"and that minus the {base:.0f} MB of a child that only imports"
        )
        print(
            "| input | F × V | float32 MB | KG target % | mode | bytes | bpvf | KG % | encode s "
            "| passes | peak RSS MB | above import MB |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for r in repeats:
            clip = long_clip(x, r)
            path = pathlib.Path(tmp) / f"chicken_x{r}.npz"
            apca.write_animation(path, clip, faces=faces, fps=24.0)
            name = "chickenCrossing" if r == 1 else f"chicken ×{r} (drift, noise)"
            mb = clip.nbytes / 2**20
            del clip
            for kg in targets:
                rows = {}
                for mode in ("memory", "stream") if r <= memory_max else ("stream",):
                    rows[mode] = res = run_child(mode, path, kg)
                    passes = res["passes"] if mode == "stream" else "–"
                    print(
                        f"| {name} | {len(x) * r} × {x.shape[1]} | {mb:.0f} | {kg:g} | {mode} "
                        f"| {res['bytes']} | {res['bpvf']:.3f} | {res['kg']:.4f} "
                        f"| {res['secs']:.1f} | {passes} | {res['rss_mb']:.0f} "
                        f"| {res['rss_mb'] - base:.0f} |",
                        flush=True,
                    )
                if len(rows) == 2:
                    m, s = rows["memory"], rows["stream"]
                    print(
                        f"|  |  |  |  | stream / memory | {s['bytes'] / m['bytes']:.4f}"
                        f"{' (identical)' if s['hash'] == m['hash'] else ''} |  |  "
                        f"| {s['secs'] / m['secs']:.2f} |  | {s['rss_mb'] / m['rss_mb']:.2f} "
                        f"| {(s['rss_mb'] - base) / (m['rss_mb'] - base):.2f} |",
                        flush=True,
                    )
            path.unlink()


def pca_accuracy(data: pathlib.Path, repeats) -> None:
    src = np.load(data / "chickenCrossing.npz")
    x = src["vertices"].astype(np.float32)
    print("\n### streaming PCA against the exact SVD (no track; per axis, worst of x, y, z)")
    print(
        "| input | F × V | power iterations | passes | max rel. error σ_1..σ_60 "
        "| residual / optimal, k = 30 | k = 60 | seconds |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in repeats:
        clip = long_clip(x, r).astype(np.float64)
        f, v, _ = clip.shape
        mean = clip.mean(0)
        ys = [clip[:, :, i] - mean[:, i] for i in range(3)]
        exact = [np.linalg.svd(y, compute_uv=False) for y in ys]

        def planes(name):
            return (
                (s, [y[s : s + _analysis.BLOCK] for y in ys]) for s in range(0, f, _analysis.BLOCK)
            )

        for q in (0, 1, 2, 3):
            t0 = time.perf_counter()
            svd = _streaming.range_svd(
                planes, f, v, cols=_streaming.DEFAULT_RANK + _streaming.OVERSAMPLE, passes=1 + q
            )
            secs = time.perf_counter() - t0
            err_s = max(float(np.max(np.abs(s[:60] / e[:60] - 1))) for (s, _), e in zip(svd, exact))
            ratios = []
            for k in (30, 60):
                ratios.append(
                    max(
                        float(
                            np.linalg.norm(y - (y @ vt[:k].T) @ vt[:k])
                            / np.sqrt((e[k:] ** 2).sum())
                        )
                        for y, (_, vt), e in zip(ys, svd, exact)
                    )
                )
            print(
                f"| {'chickenCrossing' if r == 1 else f'chicken ×{r}'} | {f} × {v} | {q} | {1 + q} "
                f"| {err_s:.2e} | {ratios[0]:.6f} | {ratios[1]:.6f} | {secs:.2f} |",
                flush=True,
            )


def main() -> None:
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2], sys.argv[3], float(sys.argv[4]), sys.argv[5])
        return
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--data",
        default=str(
            pathlib.Path(
                os.environ.get(
                    "JAXSIMP_DATA", pathlib.Path(__file__).parents[1] / ".." / "shared" / "data"
                )
            )
            / "anim"
        ),
    )
    ap.add_argument(
        "--repeats",
        type=int,
        nargs="+",
        default=[1, 5, 10],
        help="clip lengths in multiples of chickenCrossing's 400 frames",
    )
    ap.add_argument(
        "--memory-max", type=int, default=5, help="largest repeat also encoded in memory"
    )
    ap.add_argument("--targets", type=float, nargs="+", default=[0.5, 0.1])
    ap.add_argument("--no-pca", action="store_true", help="skip the PCA accuracy table")
    args = ap.parse_args()
    data = pathlib.Path(args.data)
    table(data, args.repeats, args.memory_max, args.targets)
    if not args.no_pca:
        pca_accuracy(data, [r for r in args.repeats if r <= args.memory_max])


if __name__ == "__main__":
    main()
