"""Decode throughput from the compressed bytes: .apca before/after, against meshoptimizer's
vertex codec + zstd and float32 + zstd (issue 15).

    OPENBLAS_NUM_THREADS=1 python benchmarks/decode_peers.py [--data ../shared/data/anim]
        [--kg 0.5] [--baseline 7f8e687] [--repeat 5] [--encode-repeat 2]
        [--out benchmarks/results/decode_peers.txt]

"Before" is the codec package at git revision --baseline, extracted to a temporary folder and
imported as `apca_before` into this same process; "after" is this checkout. Per clip (every
.npz of --data at KG ≤ --kg, plus a 290-vertex 18-frame procedural clip), best of --repeat
wall times, Mvf/s = F·V / seconds from the bytes in memory to float32 [F, V, 3]:

- full: `decode_frames(decode(bytes))`, "before" on the baseline encoder's file and "after" on
  this checkout's (the new decoder must decode the baseline's file to the same frames);
  parse: `decode(bytes)` (entropy stage, prediction and dequantisation: everything before the
  frames); recon: `decode_frames(record)` alone;
- FACES: the FACES chunk's decode alone (after; the connectivity coder, issue 18), and full
  without it: F·V / (full − FACES), the rest of the decoder;
- meshopt: the `meshopt` peer of benchmarks/peers.py (the same grid, temporal deltas through
  `encode_vertex_buffer`, zstd-19) at the coarsest 1/16-bit grid with KG ≤ --kg, decoded
  as zstd → `decode_vertex_buffer` per frame → cumulative sum → float32;
- f32+zstd: the frames as float32 through zstd-19, decoded to a float32 array;
- random access: `decode_frames(decode(bytes), F/2, F/2 + 10)` before and after;
- encode: `apca.encode(frames, faces, kg)` before and after, alternating, best of
  --encode-repeat; `same` says whether the two files are byte-identical.
All decode timings of a clip are taken round-robin (one of each per round), so that the load of
a shared machine falls on all columns alike.
The first call of each numba kernel compiles it (or loads it from numba's on-disk cache):
measured apart in fresh processes, with an empty cache (cold) and with the cache filled (warm).
"""

from __future__ import annotations

import argparse
import importlib.util
import io
import os
import pathlib
import subprocess
import sys
import tarfile
import tempfile
import time

import numpy as np
import zstandard

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "codec")]

import apca  # noqa: E402
import jaxsimp  # noqa: E402

ZSTD_LEVEL = 19  # as benchmarks/peers.py


def load_baseline(rev: str, folder: pathlib.Path):
    """The `apca` package at git revision `rev`, imported as `apca_before`."""
    tar = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "codec/apca"], check=True, capture_output=True
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as t:
        t.extractall(folder, filter="data")
    init = folder / "codec" / "apca" / "__init__.py"
    spec = importlib.util.spec_from_file_location(
        "apca_before", init, submodule_search_locations=[str(init.parent)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["apca_before"] = module
    spec.loader.exec_module(module)
    return module


def best(fns: dict, repeat: int) -> dict:
    """Best wall time of each callable, taken round-robin so that the machine's load (shared
    with other jobs) falls on all of them alike."""
    out = dict.fromkeys(fns, float("inf"))
    for _ in range(repeat):
        for key, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            out[key] = min(out[key], time.perf_counter() - t0)
    return out


def faces_decoder(data: bytes):
    """The FACES chunk's decode alone, by the decoder's own steps (0 s when there is none)."""
    from apca import _decode

    minor, chunks = _decode.unpack(data)
    by_type, head = _decode._index_chunks(chunks, [c.offset for c in chunks], minor)
    if not head["T"] or head["entropy"] not in _decode._container.ANS_CODECS:
        return lambda: None
    payload, at = by_type[_decode._container.FACES]
    return lambda: _decode._decode_faces(payload, at, head, minor)


def meshopt_file(frames: np.ndarray, kg: float):
    """(bytes, decode) of the meshopt peer at the coarsest grid with KG ≤ kg."""
    import meshoptimizer

    x = frames.astype(np.float64)
    lo = x.reshape(-1, 3).min(0)
    diag = jaxsimp.bbox_diagonal(frames)

    def grid(bits):
        step = diag / 2.0**bits
        return step, np.rint((x - lo) / step).astype(np.int64)

    a, b = 4 * 16, 24 * 16  # the peer's knob range, on its 1/16 grid
    while b - a > 1:
        mid = (a + b) // 2
        step, q = grid(mid / 16)
        if jaxsimp.kg_error(frames, lo + q * step) <= kg:
            b = mid
        else:
            a = mid
    step, q = grid(b / 16)
    d = np.diff(q, axis=0, prepend=0).astype(np.int32)
    blobs = [meshoptimizer.encode_vertex_buffer(np.ascontiguousarray(f)) for f in d]
    sizes = np.array([len(s) for s in blobs], np.uint32)
    blob = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(b"".join(blobs))
    n_frames, n_vertices = frames.shape[:2]
    lo32, step32 = lo.astype(np.float32), np.float32(step)

    def decode():
        raw = zstandard.ZstdDecompressor().decompress(blob)
        out = np.empty((n_frames, n_vertices, 3), np.int32)
        at = 0
        for f, n in enumerate(sizes.tolist()):
            # Its float32 default, viewed as the int32 it holds (the binding's dtype=int32 path
            # corrupts the heap in the installed version).
            out[f] = (
                meshoptimizer.decode_vertex_buffer(n_vertices, 12, raw[at : at + n])
                .view(np.int32)
                .reshape(n_vertices, 3)
            )
            at += n
        np.cumsum(out, axis=0, out=out)
        return lo32 + out.astype(np.float32) * step32

    return len(blob) + 4 * sizes.size + 32, decode


def f32_file(frames: np.ndarray):
    blob = zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(frames.astype(np.float32).tobytes())
    shape = frames.shape

    def decode():
        raw = zstandard.ZstdDecompressor().decompress(blob)
        return np.frombuffer(raw, np.float32).reshape(shape).copy()

    return len(blob), decode


FIRST_CALL = """
import pathlib, sys, time
t0 = time.perf_counter()
sys.path[:0] = [{root!r}, {codec!r}]
import apca
data = pathlib.Path({path!r}).read_bytes()
t1 = time.perf_counter()
apca.decode_frames(apca.decode(data))
t2 = time.perf_counter()
apca.decode_frames(apca.decode(data))
t3 = time.perf_counter()
print(t2 - t1, t3 - t2)
"""


def first_call(path: pathlib.Path, cache: pathlib.Path) -> tuple[float, float]:
    """(first decode, second decode) seconds in a fresh process with numba's cache at `cache`."""
    code = FIRST_CALL.format(root=str(ROOT), codec=str(ROOT / "codec"), path=str(path))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), OPENBLAS_NUM_THREADS="1")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True
    ).stdout.split()
    return float(out[0]), float(out[1])


def clips(data: pathlib.Path):
    for path in sorted(data.glob("*.npz")):
        anim = apca.read_animation(path)
        yield path.stem, np.asarray(anim.frames, np.float32), anim.faces
    frames, faces = jaxsimp.procedural_animation(n_frames=18, rings=10, segments=29)
    yield "procedural 290 v", np.asarray(frames, np.float32), faces


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "anim"))
    parser.add_argument("--kg", type=float, default=0.5, help="KG target in percent")
    parser.add_argument("--baseline", default="7f8e687", help="git revision of 'before'")
    parser.add_argument("--repeat", type=int, default=5, help="best of this many (≥ 5)")
    parser.add_argument("--encode-repeat", type=int, default=2, help="best of this many encodes")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "decode_peers.txt"))
    args = parser.parse_args()
    if os.environ.get("OPENBLAS_NUM_THREADS") != "1":
        sys.exit("set OPENBLAS_NUM_THREADS=1")
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="decode_peers_"))
    before = load_baseline(args.baseline, tmp / "baseline")
    lines = [
        f"decode_peers: KG ≤ {args.kg} %, best of {args.repeat}, 1 BLAS thread, Mvf/s from the "
        f"bytes in memory to float32 [F, V, 3]; before = {args.baseline}, after = this checkout; "
        "machine shared with other jobs (2 cores)",
        "",
    ]
    head = (
        f"{'clip':<17} {'F×V':>9} {'bytes':>7} {'full bef':>8} {'full aft':>8} {'x':>5} "
        f"{'parse bef':>9} {'parse aft':>9} {'recon':>7} {'meshopt':>7} {'f32+zstd':>8} "
        f"{'aft/mo':>6} {'FACES ms':>8} {'noF aft':>7} {'noF/mo':>6} {'RA bef s':>8} "
        f"{'RA aft s':>8} {'RA x':>5} {'enc bef s':>9} "
        f"{'enc aft s':>9} {'same':>4}"
    )
    lines += [head, "-" * len(head)]
    print("\n".join(lines), flush=True)
    files = {}
    for name, frames, faces in clips(pathlib.Path(args.data)):
        n_f, n_v = frames.shape[:2]
        vf = n_f * n_v
        enc_b, enc_a = float("inf"), float("inf")
        for _ in range(args.encode_repeat):
            t0 = time.perf_counter()
            data_b = before.encode(frames, faces=faces, kg=args.kg)
            t1 = time.perf_counter()
            data = apca.encode(frames, faces=faces, kg=args.kg)
            t2 = time.perf_counter()
            enc_b, enc_a = min(enc_b, t1 - t0), min(enc_a, t2 - t1)
        same = data == data_b
        files[name] = data
        # Each decoder times its own encoder's file (a newer encoder may write a minor the
        # baseline cannot read); the new decoder must still decode the baseline's file exactly.
        ref = before.decode_frames(before.decode(data_b))
        got = apca.decode_frames(apca.decode(data_b))
        if not np.array_equal(ref, got):
            sys.exit(f"{name}: the two decoders disagree on the baseline's file")
        rec_a = apca.decode(data)
        _, mo = meshopt_file(frames, args.kg)
        _, fz = f32_file(frames)
        a = n_f // 2
        b = min(n_f, a + 10)
        t = best(
            {
                "full_b": lambda: before.decode_frames(before.decode(data_b)),
                "full_a": lambda: apca.decode_frames(apca.decode(data)),
                "parse_b": lambda: before.decode(data_b),
                "parse_a": lambda: apca.decode(data),
                "recon": lambda: apca.decode_frames(rec_a),
                "mo": mo,
                "fz": fz,
                "ra_b": lambda: before.decode_frames(before.decode(data_b), a, b),
                "ra_a": lambda: apca.decode_frames(apca.decode(data), a, b),
                "faces": faces_decoder(data),
            },
            args.repeat,
        )
        t_full_b, t_full_a, t_parse_b, t_parse_a = (
            t["full_b"],
            t["full_a"],
            t["parse_b"],
            t["parse_a"],
        )
        t_recon, t_mo, t_fz, t_ra_b, t_ra_a = t["recon"], t["mo"], t["fz"], t["ra_b"], t["ra_a"]
        t_nof = t_full_a - t["faces"]
        row = (
            f"{name:<17} {vf:>9} {len(data):>7} {vf / t_full_b / 1e6:>8.2f} "
            f"{vf / t_full_a / 1e6:>8.2f} {t_full_b / t_full_a:>5.1f} {vf / t_parse_b / 1e6:>9.2f} "
            f"{vf / t_parse_a / 1e6:>9.2f} {vf / t_recon / 1e6:>7.1f} {vf / t_mo / 1e6:>7.1f} "
            f"{vf / t_fz / 1e6:>8.1f} {t_mo / t_full_a:>6.2f} {t['faces'] * 1e3:>8.2f} "
            f"{vf / t_nof / 1e6:>7.2f} {t_mo / t_nof:>6.2f} {t_ra_b:>8.4f} {t_ra_a:>8.4f} "
            f"{t_ra_b / t_ra_a:>5.1f} {enc_b:>9.2f} {enc_a:>9.2f} {'yes' if same else 'NO':>4}"
        )
        lines.append(row)
        print(row, flush=True)
    small = next(iter(k for k in files if k.startswith("procedural")))
    path = tmp / "small.apca"
    path.write_bytes(files[small])
    cache = tmp / "numba_cache"
    cold = first_call(path, cache)
    warm = first_call(path, cache)
    lines += [
        "",
        f"first decode in a fresh process ({small}, import excluded): cold numba cache "
        f"{cold[0]:.2f} s (second call {cold[1] * 1e3:.1f} ms), warm cache {warm[0]:.2f} s "
        f"(second call {warm[1] * 1e3:.1f} ms)",
        "columns: full/parse/recon/meshopt/f32+zstd in Mvf/s; x = after/before; aft/mo = full "
        "after ÷ meshopt; FACES = the FACES chunk's decode (after) in ms; noF = full after "
        "without it (F·V / (full − FACES)), noF/mo its ratio to meshopt; RA = decode + frames "
        "[F/2, F/2 + 10) in s; enc in s; same = files byte-identical",
    ]
    print("\n".join(lines[-3:]))
    pathlib.Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
