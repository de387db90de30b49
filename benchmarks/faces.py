"""Connectivity coding (issue 18): the FACES chunk per clip, against Draco in the same run.

For each clip of the shared data (frame 0's connectivity) and the procedural tube: bits per
vertex of FACES as the 1.1/1.2 encoder wrote it (chain differences + zstd, codec 1), of the
order-preserving traversal (codec 2, the 1.3 default), of the vertex sweep (codec 4, 1.5), of
what the encoder writes by default (the smallest of codecs 1, 2 and 4), of `--reorder` (codec 3,
vertices renumbered), and Draco's whole file at its lowest position quantisation (1 bit,
compression levels 7 and 10: its connectivity plus a few bits of positions), with our codec 3
bytes over Draco's best. Times: encode and decode of the faces in ms, best of --repeat runs
after a warm-up (numba's compile time reported apart, from a cold cache of this process); the
default's encode is `_faces_payload` (both traversals' symbols, the payloads that could win,
zstd level 19 only where it could win), its decode is the chosen codec's; every decode is
verified (the same oriented triangles; codec 3 on the renumbered faces).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/faces.py [--data DIR]
        [--repeat N] [--out benchmarks/results/faces.txt]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path[:0] = [
    str(pathlib.Path(__file__).parents[1]),
    str(pathlib.Path(__file__).parents[1] / "codec"),
]

import numpy as np  # noqa: E402

import jaxsimp  # noqa: E402
from apca._connectivity import (  # noqa: E402
    canonical_faces,
    decode_faces,
    decode_faces_sweep,
    encode_faces,
    encode_faces_sweep,
    traversal_order,
)
from apca._encode import _faces_payload  # noqa: E402
from apca._payloads import face_chain, face_unchain  # noqa: E402
from apca._zstd_planes import decode_ints, encode_ints  # noqa: E402


def _best(fn, repeat: int):
    out, best = None, np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, 1e3 * best


def _draco(points: np.ndarray, faces: np.ndarray, level: int, repeat: int):
    import DracoPy

    blob, enc = _best(
        lambda: DracoPy.encode(points, faces=faces, quantization_bits=1, compression_level=level),
        repeat,
    )
    mesh, dec = _best(lambda: DracoPy.decode(blob), repeat)
    assert len(mesh.faces) == len(faces)
    return len(blob), enc, dec


def measure(name: str, points: np.ndarray, faces: np.ndarray, repeat: int) -> dict:
    n, t = len(points), len(faces)
    f = faces.astype(np.int64)
    chain, chain_enc = _best(lambda: encode_ints(face_chain(f)), repeat)
    back, chain_dec = _best(
        lambda: face_unchain(decode_ints(chain, 3 * t, what="FACES", offset=0).reshape(t, 3)),
        repeat,
    )
    assert np.array_equal(back, f)
    kept, enc = _best(lambda: encode_faces(f, n), repeat)
    back, dec = _best(
        lambda: decode_faces(kept, n_faces=t, n_vertices=n, implicit=False, offset=0), repeat
    )
    assert np.array_equal(canonical_faces(back), canonical_faces(f))
    sweep, sw_enc = _best(lambda: encode_faces_sweep(f, n), repeat)
    back, sw_dec = _best(
        lambda: decode_faces_sweep(sweep, n_faces=t, n_vertices=n, offset=0), repeat
    )
    assert np.array_equal(canonical_faces(back), canonical_faces(f))
    (codec, default), df_enc = _best(lambda: _faces_payload(f, n, False), repeat)
    df_dec = {1: chain_dec, 2: dec, 4: sw_dec}[codec]
    (order, renumbered), ro_order = _best(lambda: _renumber(f, n), repeat)
    own, ro_enc = _best(lambda: encode_faces(renumbered, n, implicit=True), repeat)
    back, ro_dec = _best(
        lambda: decode_faces(own, n_faces=t, n_vertices=n, implicit=True, offset=0), repeat
    )
    assert np.array_equal(canonical_faces(back), canonical_faces(renumbered))
    draco = {lv: _draco(points, faces.astype(np.uint32), lv, repeat) for lv in (7, 10)}
    best_draco = min(v[0] for v in draco.values())
    return dict(
        name=name,
        V=n,
        T=t,
        chain=len(chain),
        kept=len(kept),
        sweep=len(sweep),
        default=len(default),
        codec=codec,
        own=len(own),
        draco7=draco[7][0],
        draco10=draco[10][0],
        ratio=len(own) / best_draco,
        chain_ms=chain_enc + chain_dec,
        kept_ms=(enc, dec),
        sweep_ms=(sw_enc, sw_dec),
        default_ms=(df_enc, df_dec),
        own_ms=(ro_order + ro_enc, ro_dec),
        draco_ms=draco[7][1:],
    )


def _renumber(f: np.ndarray, n: int):
    order = traversal_order(f, n)
    new = np.empty(n, np.int64)
    new[order] = np.arange(n)
    return order, new[f]


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    default = pathlib.Path(__file__).parents[1] / ".." / "shared" / "data" / "anim"
    ap.add_argument("--data", default=str(os.environ.get("JAXSIMP_DATA_ANIM", default)))
    ap.add_argument("--repeat", type=int, default=7, help="timed runs per step, best kept (7)")
    ap.add_argument("--out", default=None, help="also write the table to this file")
    args = ap.parse_args()
    t0 = time.perf_counter()
    tube_frames, tube = jaxsimp.procedural_animation(n_frames=2, rings=12, segments=24)
    warm = np.asarray(tube, np.int64)
    p = encode_faces(warm, int(warm.max()) + 1)
    decode_faces(p, n_faces=len(warm), n_vertices=int(warm.max()) + 1, implicit=False, offset=0)
    p = encode_faces_sweep(warm, int(warm.max()) + 1)
    decode_faces_sweep(p, n_faces=len(warm), n_vertices=int(warm.max()) + 1, offset=0)
    compile_s = time.perf_counter() - t0
    clips = [(path.stem, np.load(path)) for path in sorted(pathlib.Path(args.data).glob("*.npz"))]
    rows = [measure(name, d["vertices"][0], d["faces"], args.repeat) for name, d in clips] + [
        measure("procedural 12x24", np.asarray(tube_frames)[0], np.asarray(tube), args.repeat)
    ]
    bits = lambda r, key: 8 * r[key] / r["V"]  # noqa: E731
    lines = [
        "FACES bits per vertex (bytes); Draco: whole file at 1-bit positions (connectivity + "
        "positions), levels 7 / 10",
        f"{'clip':17s} {'V':>5s} {'T':>6s} {'chain (1.2)':>13s} {'kept (1.3)':>13s} "
        f"{'sweep (1.5)':>13s} {'default':>13s} c {'--reorder':>13s} {'draco 7':>13s} "
        f"{'draco 10':>13s} {'ro/draco':>8s}",
    ]
    for r in rows:
        lines.append(
            f"{r['name']:17s} {r['V']:5d} {r['T']:6d} "
            + " ".join(
                f"{bits(r, k):5.2f} ({r[k]:5d})" for k in ("chain", "kept", "sweep", "default")
            )
            + f" {r['codec']} "
            + " ".join(f"{bits(r, k):5.2f} ({r[k]:5d})" for k in ("own", "draco7", "draco10"))
            + f" {r['ratio']:8.3f}"
        )
    lines += [
        "",
        f"ms, best of {args.repeat} (encode + decode of the faces; --reorder encode includes "
        "the order)",
        f"{'clip':17s} {'chain':>7s} {'kept enc':>9s} {'kept dec':>9s} {'swp enc':>8s} "
        f"{'swp dec':>8s} {'dflt enc':>9s} {'dflt dec':>9s} {'ro enc':>7s} {'ro dec':>7s} "
        f"{'draco7 enc':>10s} {'draco7 dec':>10s}",
    ]
    for r in rows:
        lines.append(
            f"{r['name']:17s} {r['chain_ms']:7.1f} {r['kept_ms'][0]:9.1f} {r['kept_ms'][1]:9.1f} "
            f"{r['sweep_ms'][0]:8.1f} {r['sweep_ms'][1]:8.1f} {r['default_ms'][0]:9.1f} "
            f"{r['default_ms'][1]:9.1f} {r['own_ms'][0]:7.1f} {r['own_ms'][1]:7.1f} "
            f"{r['draco_ms'][0]:10.1f} {r['draco_ms'][1]:10.1f}"
        )
    lines.append(f"\nfirst call (numba compile or cache load, both kernels): {compile_s:.1f} s")
    text = "\n".join(lines)
    print(text)
    if args.out:
        pathlib.Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
