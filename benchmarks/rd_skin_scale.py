"""Where the skinned mode's ≥ 2× holds (issue 14): the procedural biped with its ground-truth
skin against the blend-shape file, over frame and vertex counts.

Per (frames, vertices) of `jaxsimp.internal.skinned_character` (20 joints, K = 4, one walk
cycle over the frames) and target KG (0.5 %, 0.1 %): the blend-shape file's bytes
(`skin=False`), the skinned file's (`skin=` the character: its hierarchy, format 1.5, or 1.6
with keyframed joint tracks where the search finds that smaller), their
ratio, and the skinned file's bytes per chunk.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/rd_skin_scale.py
        [--frames 60 120 240] [--vertices 400 1600] [--out benchmarks/results/rd_skin.txt]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path[:0] = [
    str(pathlib.Path(__file__).parents[1]),
    str(pathlib.Path(__file__).parents[1] / "codec"),
]

import apca  # noqa: E402
import jaxsimp  # noqa: E402
from jaxsimp.internal import skinned_character  # noqa: E402

TARGETS = (0.5, 0.1)
CHUNKS = ("HEAD", "MEAN", "BASES", "COEFFS", "SKIN", "JOINTS", "FACES")


def _chunk_bytes(data: bytes) -> dict[str, int]:
    out: dict[str, int] = {}
    for chunk in apca.info(data)["chunks"]:
        out[chunk["type"]] = out.get(chunk["type"], 0) + chunk["bytes"]
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="*", default=[60, 120, 240])
    ap.add_argument("--vertices", type=int, nargs="*", default=[400, 1600])
    ap.add_argument("--out", type=pathlib.Path, default=None, help="append the table here")
    args = ap.parse_args(argv)
    lines = [
        "rd_skin_scale: the biped (20 joints, K = 4, ground-truth skin with its hierarchy) "
        "against blend shapes",
        "",
        f"{'F':>4} {'V':>5} {'KG%':>4} {'blend B':>8} {'skin B':>7} {'ratio':>6} {'KG got':>7}  "
        + " ".join(f"{c:>6}" for c in CHUNKS),
    ]
    print("\n".join(lines), flush=True)
    for n_vertices in args.vertices:
        for n_frames in args.frames:
            c = skinned_character(n_frames=n_frames, n_vertices=n_vertices)
            v = c.frames.shape[1]
            for kg in TARGETS:
                blend = apca.encode(c.frames, faces=c.faces, kg=kg, skin=False)
                data = apca.encode(c.frames, faces=c.faces, kg=kg, skin=c)
                got = jaxsimp.animation_errors(c.frames, apca.decode_frames(apca.decode(data)))
                parts = _chunk_bytes(data)
                row = (
                    f"{n_frames:>4} {v:>5} {kg:>4} {len(blend):>8} {len(data):>7} "
                    f"{len(blend) / len(data):6.2f} {got['kg']:7.4f}  "
                    + " ".join(f"{parts.get(name, 0):>6}" for name in CHUNKS)
                )
                print(row, flush=True)
                lines.append(row)
    if args.out:
        with open(args.out, "a") as fh:
            fh.write("\n".join(lines) + "\n\n")


if __name__ == "__main__":
    main()
