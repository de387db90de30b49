"""What the encoder's `refine` tool buys: the R-D table before / after, per clip.

For each clip of DIR (*.npz with `vertices` and `faces`) and each KG target, today's encoder
(`apca.encode(kg=T)`) and the refined one (`refine=True`) run in this process, alternating:
refined first after baseline, then the other way round; times are the best of the two runs
(the refined one's first run is compile + encode, and the compile is its excess over the
second). Prints whole-file bytes and bpvf, the achieved KG, times, and the geometric mean of the
bpvf ratios (refined / baseline) per target.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/refine.py \\
        [--data DIR] [--kg 0.5 0.1] [--clips NAME ...] [--frames N]
"""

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


def _run(x, faces, kg, refine):
    t = time.perf_counter()
    data = apca.encode(x, faces=faces, kg=kg, refine=refine)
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
        f"{'bytes':>8} {'bpvf':>6} {'KG %':>7} {'enc s':>6} {'comp s':>6} | {'ratio':>6} {'t x':>5}"
    )
    print(f"{'':22} {'today (refine off)':^31} | {'refine on':^38} |")
    ratios = {kg: [] for kg in args.kg}
    for path in paths:
        z = np.load(path)
        x, faces = z["vertices"], z["faces"]
        if args.frames:
            x = x[: args.frames]
        f, v, _ = x.shape
        for kg in args.kg:
            base, tb1 = _run(x, faces, kg, False)
            ref, tr1 = _run(x, faces, kg, True)
            ref2, tr2 = _run(x, faces, kg, True)
            base2, tb2 = _run(x, faces, kg, False)
            assert ref == ref2 and base == base2, "the encoder is not deterministic"
            tb, tr = min(tb1, tb2), tr2
            out = []
            for data in (base, ref):
                err = jaxsimp.kg_error(x, apca.decode_frames(apca.decode(data)))
                out.append((len(data), jaxsimp.bpvf(len(data), f, v), err))
            ratio = out[1][1] / out[0][1]
            ratios[kg].append(ratio)
            print(
                f"{path.stem:16} {kg:5.2f} {out[0][0]:8d} {out[0][1]:6.3f} {out[0][2]:7.4f} "
                f"{tb:6.2f} | {out[1][0]:8d} {out[1][1]:6.3f} {out[1][2]:7.4f} {tr:6.2f} "
                f"{max(tr1 - tr2, 0.0):6.1f} | {ratio:6.4f} {tr / tb:5.2f}",
                flush=True,
            )
    for kg, r in ratios.items():
        g = float(np.exp(np.mean(np.log(r)))) if r else float("nan")
        print(f"KG {kg:g}: geometric mean of bpvf ratios (refined / today) {g:.4f} ({g - 1:+.2%})")


if __name__ == "__main__":
    main()
