"""What rate–distortion optimised quantisation buys: the R-D table before / after, per clip.

For each clip of DIR (*.npz with `vertices` and `faces`) and each KG target, the encoder as it
was before RDOQ (`apca._search` with RDOQ_LAMBDA = 0, the loop predicting with weight 0, no row
floor, no second pruned search, the search aiming at 98.5 % of the target and ending within 3 %
of it, no rate-aware refit of the rows: the encoder of issue 13's time, byte for byte) and
today's default run in this process, alternating (before, after, after, before); times are
the best of the two runs of each (the encoder is NumPy: no compile). Prints whole-file bytes
and bpvf, the KG of the decoded file, the encode times and the geometric mean of the bpvf
ratios per target.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/rdoq.py \\
        [--data DIR] [--kg 0.5 0.1] [--clips NAME ...] [--frames N]
"""

import argparse
import contextlib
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
from apca import _search  # noqa: E402

BEFORE = {
    "RDOQ_LAMBDA": 0.0,
    "LOOP_WEIGHTS": False,
    "PRUNE_DEFAULT": 0.0,
    "PRUNE": 0.0,
    "CLOSE": 0.97,
    "AIM": 0.985,
    "REFIT": 0.0,
}


@contextlib.contextmanager
def policy(values):
    """`apca._search`'s module constants set to `values` inside the block."""
    old = {k: getattr(_search, k) for k in values}
    for k, v in values.items():
        setattr(_search, k, v)
    try:
        yield
    finally:
        for k, v in old.items():
            setattr(_search, k, v)


def _run(x, faces, kg, before):
    with policy(BEFORE if before else {}):
        t = time.perf_counter()
        data = apca.encode(x, faces=faces, kg=kg)
        return data, time.perf_counter() - t


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=str(pathlib.Path(__file__).parents[2] / "shared/data/anim"))
    p.add_argument("--kg", type=float, nargs="+", default=[0.5, 0.1])
    p.add_argument("--clips", nargs="*", default=None)
    p.add_argument("--frames", type=int, default=None, help="first N frames only")
    args = p.parse_args()
    paths = sorted(pathlib.Path(args.data).glob("*.npz"))
    if args.clips:
        paths = [q for q in paths if q.stem in args.clips]
    print(
        f"{'clip':16} {'KG T':>5} {'bytes':>8} {'bpvf':>6} {'KG %':>7} {'enc s':>6} | "
        f"{'bytes':>8} {'bpvf':>6} {'KG %':>7} {'enc s':>6} | {'ratio':>6} {'t x':>5}"
    )
    print(f"{'':22} {'before (issue 13)':^31} | {'after (RDOQ, floors, refit)':^31} |")
    ratios = {kg: [] for kg in args.kg}
    for path in paths:
        z = np.load(path)
        x, faces = z["vertices"], z["faces"]
        if args.frames:
            x = x[: args.frames]
        f, v, _ = x.shape
        for kg in args.kg:
            base, tb1 = _run(x, faces, kg, True)
            new, tn1 = _run(x, faces, kg, False)
            new2, tn2 = _run(x, faces, kg, False)
            base2, tb2 = _run(x, faces, kg, True)
            if new != new2 or base != base2:
                raise SystemExit("the encoder is not deterministic")
            tb, tn = min(tb1, tb2), min(tn1, tn2)
            out = []
            for data in (base, new):
                err = jaxsimp.kg_error(x, apca.decode_frames(apca.decode(data)))
                out.append((len(data), jaxsimp.bpvf(len(data), f, v), err))
            ratio = out[1][1] / out[0][1]
            ratios[kg].append(ratio)
            print(
                f"{path.stem:16} {kg:5.2f} {out[0][0]:8d} {out[0][1]:6.3f} {out[0][2]:7.4f} "
                f"{tb:6.2f} | {out[1][0]:8d} {out[1][1]:6.3f} {out[1][2]:7.4f} {tn:6.2f} | "
                f"{ratio:6.4f} {tn / tb:5.2f}",
                flush=True,
            )
    for kg, r in ratios.items():
        g = float(np.exp(np.mean(np.log(r)))) if r else float("nan")
        print(f"KG {kg:g}: geometric mean of bpvf ratios (after / before) {g:.4f} ({g - 1:+.2%})")


if __name__ == "__main__":
    main()
