"""Codec round trip on the shared animations: size, rate, errors, encode and decode times.

    OPENBLAS_NUM_THREADS=1 python benchmarks/codec.py [--kg 0.5] [--data ../shared/data/anim]

For each sequence: encode (first call = compile + run, then a steady-state call), decode with
NumPy (whole clip) and with the jit-compiled JAX decoder (compile apart), and the four figures
(KG, RMS, max, bpvf). Baseline in the same run: raw float32 (96 bpvf) and float32 + zstd.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np
import zstandard

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "codec")]

import apca  # noqa: E402
import jaxsimp  # noqa: E402


def _time(fn, repeat: int = 1):
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "anim"))
    parser.add_argument(
        "--kg", type=float, nargs="+", default=[0.5], help="target KG errors in percent"
    )
    args = parser.parse_args()
    files = sorted(pathlib.Path(args.data).glob("*.npz"))
    if not files:
        sys.exit(f"no .npz animations under {args.data}")
    try:
        from threadpoolctl import threadpool_info

        blas = ", ".join(
            f"{i['internal_api']} {i['num_threads']} thread(s)" for i in threadpool_info()
        )
    except ImportError:
        blas = "threadpoolctl not installed"
    print(f"BLAS: {blas}")
    header = (
        f"{'sequence':<16} {'F':>4} {'V':>5} {'target':>6} {'bytes':>8} {'bpvf':>7} {'KG %':>7} "
        f"{'RMS %':>8} {'max %':>8} {'bases':>10} {'enc 1st s':>9} {'enc s':>6} {'dec s':>6} "
        f"{'jax 1st':>7} {'jax s':>6} {'zstd bpvf':>9}"
    )
    print(header)
    print("-" * len(header))
    for path in files:
        anim = apca.read_animation(path)
        frames = anim.frames
        n_frames, n_vertices = frames.shape[:2]
        zstd_bytes = len(
            zstandard.ZstdCompressor(level=19).compress(frames.astype("<f4").tobytes())
        )
        for kg in args.kg:
            data, first = _time(lambda: apca.encode(frames, faces=anim.faces, kg=kg))
            again, steady = _time(lambda: apca.encode(frames, faces=anim.faces, kg=kg))
            if again != data:
                sys.exit(f"{path.name}: encoder is not deterministic")
            rec = apca.decode(data)
            decoded, dec = _time(lambda: apca.decode_frames(rec), repeat=3)
            _, jax_first = _time(lambda: apca.jax_frames(rec).block_until_ready())
            jax_out, jax_s = _time(lambda: apca.jax_frames(rec).block_until_ready(), repeat=3)
            if np.abs(np.asarray(jax_out) - decoded).max() > 1e-5 * jaxsimp.bbox_diagonal(decoded):
                sys.exit(f"{path.name}: JAX and NumPy decoders disagree")
            err = jaxsimp.animation_errors(frames, decoded)
            k = ",".join(map(str, rec.n_bases))
            print(
                f"{path.stem:<16} {n_frames:>4} {n_vertices:>5} {kg:>6g} {len(data):>8} "
                f"{jaxsimp.bpvf(len(data), n_frames, n_vertices):>7.3f} "
                f"{err['kg']:>7.4f} {err['rms']:>8.5f} {err['max']:>8.5f} {k:>10} "
                f"{first:>9.2f} {steady:>6.2f} {dec:>6.3f} {jax_first:>7.2f} {jax_s:>6.3f} "
                f"{jaxsimp.bpvf(zstd_bytes, n_frames, n_vertices):>9.2f}"
            )


if __name__ == "__main__":
    main()
