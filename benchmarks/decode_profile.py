"""Where the time of a full decode goes, stage by stage, and what the BASES symbols look like
(issue 15: which stage bounds decode speed, and what a decode-friendly layout could save).

    OPENBLAS_NUM_THREADS=1 python benchmarks/decode_profile.py [--data ../shared/data/anim]
        [--kg 0.5] [--repeat 11] [--out benchmarks/results/decode_profile.txt]

Per clip (every .npz of --data encoded at KG ≤ --kg), best of --repeat CPU times of this process
(`time.process_time`: on a shared machine, time spent descheduled is not counted), taken
round-robin, in ms:
- full: `decode_frames(decode(bytes))`; parse: `decode(bytes)`;
- FACES: the FACES chunk alone; levels: `mesh_levels` over the decoded faces;
- BASES: the BASES payload to integer fields (`unpack_bases`); of which entropy: its context
  rows decoded to residuals (`_contexts.read_rows`), the rest being the spatial reconstruction;
- recon: `decode_frames(record)`; of which GEMM: the three float32 products alone.
Then, of the BASES residuals: their count, the share that is 0, the share lying in a (row,
level) group that is all 0, and the share of runs of 16 residuals (level order) that are all 0:
what per-group "all zero" flags could skip at most.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "codec")]

import apca  # noqa: E402
from apca import _contexts, _decode, _payloads, _prediction, _rans  # noqa: E402


def best(fns: dict, repeat: int) -> dict:
    out = dict.fromkeys(fns, float("inf"))
    for _ in range(repeat):
        for key, fn in fns.items():
            t0 = time.process_time()
            fn()
            out[key] = min(out[key], time.process_time() - t0)
    return out


def stages(data: bytes, repeat: int) -> tuple[dict, dict]:
    minor, chunks = _decode.unpack(data)
    by_type, head = _decode._index_chunks(chunks, [c.offset for c in chunks], minor)
    head_, payloads, levels, parts = _decode.ans_codes(data)
    faces_payload, faces_at = by_type[_decode._container.FACES]
    faces = _decode._decode_faces(faces_payload, faces_at, head, minor)
    q_mean, ks = parts[0], head["k"]
    bases, _ = payloads["BASES"]
    record = apca.decode(data)
    n, v = record.n_frames, record.n_vertices
    g = [_decode._stack32([record.bases[a], record.mean[None, :, a]]) for a in range(3)]
    c = [_decode._stack32([record.coeffs[a].T, np.ones((1, n))]).T.copy() for a in range(3)]
    planes = np.empty((3, n, v), np.float32)

    def entropy():
        reader = _rans.BlockReader(bases, what="BASES", offset=0, skew=True)
        for k in ks:
            reader.read(k)
            reader.read(k)
            _contexts.read_rows(reader, k, np.zeros(v, np.int64), levels)

    def gemm():
        for a in range(3):
            np.matmul(c[a], g[a], out=planes[a])

    fns = {
        "full": lambda: apca.decode_frames(apca.decode(data)),
        "parse": lambda: apca.decode(data),
        "FACES": lambda: _decode._decode_faces(faces_payload, faces_at, head, minor),
        "levels": lambda: _prediction.mesh_levels(faces, v),
        "BASES": lambda: _payloads.unpack_bases(
            bases, 0, ks=ks, q_mean=q_mean, levels=levels, skew=True
        ),
        "entropy": entropy,
        "recon": lambda: apca.decode_frames(record),
        "GEMM": gemm,
    }
    for fn in fns.values():
        fn()
    t = best(fns, repeat)
    _, _, weights = _payloads.unpack_bases(bases, 0, ks=ks, q_mean=q_mean, levels=levels, skew=True)
    total = zero = in_zero_groups = runs = zero_runs = 0
    b = levels.bounds
    for qb, w in zip(parts[1], weights):
        r = _payloads.basis_residuals(qb, q_mean, levels, w)
        total += r.size
        zero += int((r == 0).sum())
        for ell in range(b.size - 1):
            group = r[:, b[ell] : b[ell + 1]]
            in_zero_groups += group.shape[1] * int((np.abs(group).max(1) == 0).sum())
        m = r.shape[1] // 16 * 16
        blocks = np.abs(r[:, :m]).reshape(r.shape[0], -1, 16).max(2)
        runs += blocks.size
        zero_runs += int((blocks == 0).sum())
    stats = {
        "symbols": total,
        "zero": zero / total,
        "zero groups": in_zero_groups / total,
        "zero 16-runs": zero_runs / runs,
    }
    return t, stats


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "anim"))
    parser.add_argument("--kg", type=float, default=0.5, help="KG target in percent")
    parser.add_argument("--repeat", type=int, default=11, help="best of this many")
    parser.add_argument(
        "--out", default=str(ROOT / "benchmarks" / "results" / "decode_profile.txt")
    )
    args = parser.parse_args()
    keys = ["full", "parse", "FACES", "levels", "BASES", "entropy", "recon", "GEMM"]
    lines = [
        f"decode_profile: KG ≤ {args.kg} %, best of {args.repeat} CPU times (process_time), "
        "1 BLAS thread, ms; machine shared with other jobs (2 cores)",
        "",
        f"{'clip':<16} {'F×V':>8} "
        + " ".join(f"{k:>7}" for k in keys)
        + f" {'symbols':>8} {'zero':>5} {'0-grp':>5} {'0-16':>5}",
    ]
    lines.append("-" * len(lines[-1]))
    print("\n".join(lines), flush=True)
    for path in sorted(pathlib.Path(args.data).glob("*.npz")):
        anim = apca.read_animation(path)
        frames = np.asarray(anim.frames, np.float32)
        data = apca.encode(frames, faces=anim.faces, kg=args.kg)
        t, s = stages(data, args.repeat)
        row = (
            f"{path.stem:<16} {frames.shape[0] * frames.shape[1]:>8} "
            + " ".join(f"{t[k] * 1e3:>7.2f}" for k in keys)
            + f" {s['symbols']:>8} {s['zero']:>5.2f} {s['zero groups']:>5.2f}"
            f" {s['zero 16-runs']:>5.2f}"
        )
        lines.append(row)
        print(row, flush=True)
    lines += [
        "",
        "entropy is part of BASES (the rest: spatial reconstruction), GEMM part of recon; "
        "zero = share of BASES residuals that are 0, 0-grp = share in an all-zero (row, level) "
        "group, 0-16 = share of all-zero 16-symbol runs",
    ]
    pathlib.Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
