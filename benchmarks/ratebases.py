"""What the rate-aware basis refit buys: the R-D table of three encoders, per clip.

For each clip of DIR (*.npz with `vertices` and `faces`) and each KG target, three encoders run
in this process, alternating (issue, main, new, new, main, issue):
- issue: the encoder when issue 13 was filed (benchmarks/rdoq.py's "before": no RDOQ, loop
  weight 0, no row floors, the old stopping rule, no refit);
- main: the RDOQ encoder of 1.5 (`apca._search.REFIT` = 0);
- new: today's default (the rows refitted to cheaper mesh-prediction residuals before RDOQ,
  `apca._basis_refit`).
Prints whole-file bytes, bpvf, the KG of the decoded file and the encode time (best of the two
runs of each; the encoder is NumPy: no compile) per encoder, the bpvf ratios new/main and
new/issue, the encode-time ratio new/issue, and per target the geometric means of the ratios.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/ratebases.py \\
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
import rdoq  # noqa: E402

import apca  # noqa: E402
import jaxsimp  # noqa: E402

POLICIES = {"issue": rdoq.BEFORE, "main": {"REFIT": 0.0}, "new": {}}


def _run(x, faces, kg, name):
    with rdoq.policy(POLICIES[name]):
        t = time.perf_counter()
        data = apca.encode(x, faces=faces, kg=kg)
        return data, time.perf_counter() - t


def _gmean(r):
    return float(np.exp(np.mean(np.log(r)))) if r else float("nan")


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
    names = tuple(POLICIES)
    head = " | ".join(f"{n + ' bytes':>11} {'bpvf':>6} {'KG %':>6} {'s':>5}" for n in names)
    print(f"{'clip':16} {'KG T':>5} | {head} | {'new/main':>8} {'new/iss':>7} {'t x':>5}")
    ratios = {kg: ([], [], []) for kg in args.kg}
    for path in paths:
        z = np.load(path)
        x, faces = z["vertices"], z["faces"]
        if args.frames:
            x = x[: args.frames]
        f, v, _ = x.shape
        for kg in args.kg:
            files, times = {}, {n: [] for n in names}
            for name in names + names[::-1]:
                data, dt = _run(x, faces, kg, name)
                if files.setdefault(name, data) != data:
                    raise SystemExit("the encoder is not deterministic")
                times[name].append(dt)
            row = {}
            for name in names:
                data = files[name]
                err = jaxsimp.kg_error(x, apca.decode_frames(apca.decode(data)))
                row[name] = (len(data), jaxsimp.bpvf(len(data), f, v), err, min(times[name]))
            r_main = row["new"][1] / row["main"][1]
            r_issue = row["new"][1] / row["issue"][1]
            t_x = row["new"][3] / row["issue"][3]
            for acc, val in zip(ratios[kg], (r_main, r_issue, t_x)):
                acc.append(val)
            cells = " | ".join(f"{n:11d} {b:6.3f} {e:6.4f} {t:5.2f}" for n, b, e, t in row.values())
            print(
                f"{path.stem:16} {kg:5.2f} | {cells} | {r_main:8.4f} {r_issue:7.4f} {t_x:5.2f}",
                flush=True,
            )
    for kg, (r_main, r_issue, t_x) in ratios.items():
        gm, gi = _gmean(r_main), _gmean(r_issue)
        print(
            f"KG {kg:g}: geometric mean of bpvf ratios new/main {gm:.4f} ({gm - 1:+.2%}), "
            f"new/issue {gi:.4f} ({gi - 1:+.2%}); encode time new/issue "
            f"{min(t_x):.2f}–{max(t_x):.2f}×"
        )


if __name__ == "__main__":
    main()
