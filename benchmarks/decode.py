"""apca.decode_frames against bare NumPy GEMMs of the same bases (issue "apca rate–distortion").

    OPENBLAS_NUM_THREADS=1 python benchmarks/decode.py [--data ../shared/data/anim] [--kg 0.5]

Per sequence, encoded at the KG target: best of 20 wall times of the three per-axis GEMMs
coeffs[a] @ bases[a] in float64 (the record's dtype) and in float32, and of decode_frames (mean,
affine and the interleaved float32 [F, V, 3] output included), and of the JAX decoder
`jaxsimp.pca_frames` on the record's arrays already on the device as float32 (the ML use; its
compile time apart, output fetched with np.asarray); the same with a random per-frame affine put
into the record. Both decodes are verified against the record's formula in float64.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "codec")]

import jax.numpy as jnp  # noqa: E402

import apca  # noqa: E402
import jaxsimp  # noqa: E402


def _best(fn, repeat: int = 20) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _reference(rec: apca.Record) -> np.ndarray:
    y = np.stack([rec.mean[:, a] + rec.coeffs[a] @ rec.bases[a] for a in range(3)], -1)
    return np.matmul(y, rec.affine[:, :3, :3].transpose(0, 2, 1)) + rec.affine[:, None, :3, 3]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "anim"))
    parser.add_argument("--kg", type=float, default=0.5, help="target KG error in percent")
    args = parser.parse_args()
    files = sorted(pathlib.Path(args.data).glob("*.npz"))
    if not files:
        sys.exit(f"no .npz animations under {args.data}")
    header = (
        f"{'sequence':<26} {'k':>15} {'gemm f64 s':>10} {'gemm f32 s':>10} {'decode s':>9} "
        f"{'dec/f64':>7} {'err/diag':>9}"
        f" {'jax s':>8} {'jax/f64':>7} {'compile s':>9}"
    )
    print(header)
    print("-" * len(header))
    rng = np.random.default_rng(0)
    for path in files:
        anim = apca.read_animation(path)
        rec = apca.decode(apca.encode(anim.frames, faces=anim.faces, kg=args.kg))
        affine = np.tile(np.eye(4), (rec.n_frames, 1, 1))
        affine[:, :3, :] += 0.1 * rng.standard_normal((rec.n_frames, 3, 4))
        for label, r in (
            (path.stem, rec),
            (path.stem + " +affine", dataclasses.replace(rec, affine=affine)),
        ):
            b32 = [b.astype(np.float32) for b in r.bases]
            c32 = [c.astype(np.float32) for c in r.coeffs]
            g64 = _best(lambda: [r.coeffs[a] @ r.bases[a] for a in range(3)])
            g32 = _best(lambda: [c32[a] @ b32[a] for a in range(3)])
            dec = _best(lambda: apca.decode_frames(r))
            ref = _reference(r)
            err = float(np.abs(apca.decode_frames(r) - ref).max()) / jaxsimp.bbox_diagonal(ref)
            if err > 1e-6:
                sys.exit(
                    f"{label}: decode_frames is {err:.2e} of the diagonal off the record's formula"
                )
            dev = [
                jnp.asarray(r.mean, jnp.float32),
                tuple(jnp.asarray(b, jnp.float32) for b in r.bases),
                tuple(jnp.asarray(c, jnp.float32) for c in r.coeffs),
                jnp.asarray(r.affine, jnp.float32),
            ]
            t0 = time.perf_counter()
            jaxsimp.pca_frames(*dev).block_until_ready()
            compile_s = time.perf_counter() - t0
            jx = _best(lambda: np.asarray(jaxsimp.pca_frames(*dev)))
            jerr = float(
                np.abs(np.asarray(jaxsimp.pca_frames(*dev)) - ref).max()
            ) / jaxsimp.bbox_diagonal(ref)
            if jerr > 1e-6:
                sys.exit(
                    f"{label}: pca_frames is {jerr:.2e} of the diagonal off the record's formula"
                )
            print(
                f"{label:<26} {str(r.n_bases):>15} {g64:>10.4f} {g32:>10.4f} {dec:>9.4f} "
                f"{dec / g64:>7.2f} {err:>9.2e}"
                f" {jx:>8.4f} {jx / g64:>7.2f} {compile_s:>9.2f}"
            )


if __name__ == "__main__":
    main()
