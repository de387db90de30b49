"""What each lossless tool of format 1.1 buys, at equal distortion (the same quantised plan).

For each sequence, the R-D search at KG 0.5 % (no affine track) gives one plan; its integers are
then coded with each tool removed in turn and the bpvf (without FACES) is printed.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/rd_ablation.py \\
        [--data DIR] [--kg 0.5]
"""

import argparse
import os
import pathlib
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path[:0] = [
    str(pathlib.Path(__file__).parents[1]),
    str(pathlib.Path(__file__).parents[1] / "codec"),
]

import numpy as np  # noqa: E402

from apca import _analysis, _payloads, _prediction, _search  # noqa: E402
from apca._rans import encode_blocks  # noqa: E402
from apca._zstd_planes import encode_ints  # noqa: E402


def coded(plan, levels, *, w, contexts=True, coder=encode_blocks, temporal=True):
    edges = _payloads.ACTIVITY_EDGES
    if not contexts:
        _payloads.ACTIVITY_EDGES = np.array([], np.int64)
    try:
        chunks = [
            _payloads.mean_blocks(plan.q_mean, levels, w[0]),
            [
                b
                for qb, e, wr in zip(plan.q_bases, plan.e_sigma, w[1])
                for b in _payloads.basis_blocks(qb, e, wr, plan.q_mean, levels)
            ],
            [
                c
                for qc in plan.q_coeffs
                for c in (_prediction.delta_residual(qc) if temporal else qc).T
            ],
        ]
    finally:
        _payloads.ACTIVITY_EDGES = edges
    return sum(len(coder(blocks)) for blocks in chunks)


def zstd_planes(blocks):
    return encode_ints(np.concatenate([np.ravel(b) for b in blocks]))


def main():
    ap = argparse.ArgumentParser()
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
    ap.add_argument("--kg", type=float, default=0.5)
    args = ap.parse_args()
    cols = ["1.1 (all)", "no ctx", "w=0", "Morton", "no t-delta", "zstd", "zstd+w=0,noctx"]
    print(f"bpvf without FACES at KG {args.kg} %, same quantised plan per row")
    print(f"{'sequence':16s} " + " ".join(f"{c:>14s}" for c in cols))
    for path in sorted(pathlib.Path(args.data).glob("*.npz")):
        d = np.load(path)
        x, faces = d["vertices"].astype(np.float64), d["faces"]
        f, v = x.shape[:2]
        an = _analysis.analyse(x, faces, affine=None)
        plan, _ = _search.search(an, _analysis.kg_quality(args.kg))
        w = _search.predictor_weights(plan, an.levels)
        zero = (0, tuple(np.zeros_like(r) for r in w[1]))
        sizes = [
            coded(plan, an.levels, w=w),
            coded(plan, an.levels, w=w, contexts=False),
            coded(plan, an.levels, w=zero),
            coded(plan, None, w=zero),
            coded(plan, an.levels, w=w, temporal=False),
            coded(plan, an.levels, w=w, coder=zstd_planes),
            coded(plan, an.levels, w=zero, contexts=False, coder=zstd_planes),
        ]
        print(f"{path.stem:16s} " + " ".join(f"{8 * n / (f * v):14.3f}" for n in sizes), flush=True)


if __name__ == "__main__":
    main()
