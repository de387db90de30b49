"""The skinned mode's rate–distortion (issue 14): whole-file bpvf with skinning allowed and not.

Per clip (the shared data's four and the procedural low-poly biped `skinned_character`, linear
blend skinning by construction) and per target KG (0.5 % and 0.1 %): the blend-shape file
(`skin=False`, the 1.3 encoder's), the file with the skinned mode allowed (`skin="auto"`: the
search decomposes with each bone count of `apca.SKIN_BONES` below V and keeps the smallest of
those and blend shapes), and on the biped the file given its ground-truth skin (`skin=` its
skinning: the codec without decomposition error). Columns: bpvf, ratio blend / allowed, the
bones chosen (0: blend shapes won), the measured KG, encode seconds without the
decomposition, and the decompositions' seconds (`jaxsimp.skin_decompose` once per bone count,
JAX compile included; skin="auto" pays them on every encode).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/rd_skin.py [--data DIR]
        [--clips biped NAME ...] [--bones 8 16 ...] [--out benchmarks/results/rd_skin.txt]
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

import apca  # noqa: E402
import jaxsimp  # noqa: E402
from apca import _encode  # noqa: E402
from jaxsimp.internal import skinned_character  # noqa: E402

DATA = pathlib.Path(__file__).parents[2] / "shared" / "data" / "anim"
CLIPS = ("biped", "chickenCrossing", "horse-gallop", "pcow", "pdance")
TARGETS = (0.5, 0.1)


def _clips(data: pathlib.Path, names):
    for name in names:
        if name == "biped":
            c = skinned_character()
            yield "biped (LBS)", c.frames, c.faces, c
            continue
        path = data / f"{name}.npz"
        if path.exists():
            z = np.load(path)
            yield name, z["vertices"].astype(np.float32), z["faces"].astype(np.int64), None


def _encode_timed(frames, faces, kg, skin):
    t0 = time.perf_counter()
    data = apca.encode(frames, faces=faces, kg=kg, skin=skin)
    seconds = time.perf_counter() - t0
    rec = apca.decode(data)
    kg_got = jaxsimp.animation_errors(frames, apca.decode_frames(rec))["kg"]
    info = apca.info(data)
    bones = info["skin"]["B"] if info["skin"] else 0
    return info["bpvf"], bones, kg_got, seconds


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=pathlib.Path, default=DATA)
    ap.add_argument("--clips", nargs="*", default=list(CLIPS))
    ap.add_argument("--bones", type=int, nargs="*", default=None, help="override SKIN_BONES")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="append the table here")
    args = ap.parse_args(argv)
    if args.bones:
        _encode.SKIN_BONES = tuple(args.bones)
    lines = [
        "rd_skin: whole-file bpvf, skinned mode allowed or not (CPU, 1 BLAS thread, a machine "
        "shared with other jobs: times are indicative)",
        f"candidates: bones {_encode.SKIN_BONES}, skin noise fractions {_encode.SKIN_NOISE}, K = 4",
        "",
        f"{'clip':16} {'F×V':>11} {'KG%':>4} {'blend':>7} {'allowed':>7} {'ratio':>6} "
        f"{'bones':>5} {'KG got':>7} {'t blend':>8} {'t allowed':>9} {'t decomp':>8}",
    ]
    print("\n".join(lines), flush=True)
    warm = skinned_character(n_frames=8, n_joints=4, n_vertices=40)  # compile the kernels first
    apca.encode(warm.frames, faces=warm.faces, kg=0.5, skin=warm)
    for name, frames, faces, truth in _clips(args.data, args.clips):
        f, v, _ = frames.shape
        # The decompositions once per clip and bone count (what skin="auto" runs per encode),
        # then every candidate in one search: skin= the list.
        t0 = time.perf_counter()
        skins = [
            _encode._decompose(np.asarray(frames, np.float64), faces, n)
            for n in _encode.SKIN_BONES
            if n < v
        ]
        t_decomp = time.perf_counter() - t0
        for kg in TARGETS:
            blend = _encode_timed(frames, faces, kg, False)
            runs = [("auto", _encode_timed(frames, faces, kg, skins))]
            if truth is not None:
                runs.append(("truth", _encode_timed(frames, faces, kg, truth)))
            for label, (bpvf, bones, kg_got, seconds) in runs:
                row = (
                    f"{name + ('' if label == 'auto' else ' [gt skin]'):16} {f:>4}×{v:<6} "
                    f"{kg:>4} {blend[0]:7.3f} {bpvf:7.3f} {blend[0] / bpvf:6.2f} {bones:>5} "
                    f"{kg_got:7.4f} {blend[3]:8.1f} {seconds:9.1f} "
                    f"{t_decomp if label == 'auto' else 0.0:8.1f}"
                )
                print(row, flush=True)
                lines.append(row)
    if args.out:
        with open(args.out, "a") as fh:
            fh.write("\n".join(lines) + "\n\n")


if __name__ == "__main__":
    main()
