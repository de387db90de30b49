"""Rate–distortion of .apca against the peers a user could pick instead (issue
"apca rate–distortion").

For each sequence and KG target (1, 0.5, 0.1 %): our bpvf (whole file, and without the optional
FACES chunk, which the peers other than Draco do not store either), each peer's cheapest bpvf at
that KG (benchmarks/peers.py, searched on its knob), and the ratio of ours to the best peer. Every
decode is verified (KG measured on the decoded frames). An R-D plot per sequence goes to
benchmarks/out/rd_NAME.png. Also: the thesis' headline case, horse-gallop under a smooth
time-varying similarity transform (its fig. 5.5), PCA vs affine + PCA.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/rd.py [--data DIR] [--only NAME ...]
        [--no-draco] [--targets 1 0.5 0.1]
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path[:0] = [
    str(pathlib.Path(__file__).parent),
    str(pathlib.Path(__file__).parents[1]),
    str(pathlib.Path(__file__).parents[1] / "codec"),
]

import numpy as np  # noqa: E402
import peers  # noqa: E402

import apca  # noqa: E402
import jaxsimp  # noqa: E402
from apca import _container  # noqa: E402
from apca._container import unpack  # noqa: E402

OUT = pathlib.Path(__file__).parent / "out"
# The issue's measured best peer (bpvf at KG 0.5 %, 0.1 %), for comparison with our harness.
ISSUE_BEST = {
    "chickenCrossing": (2.90, 4.84),
    "pdance": (3.25, 5.23),
    "pcow": (6.70, 13.3),
    "horse-gallop": (3.61, 5.86),
}


def ours(frames, faces, target):
    t0 = time.perf_counter()
    data = apca.encode(frames, faces=faces, kg=target)
    t1 = time.perf_counter()
    rec = apca.decode(data)
    dec = apca.decode_frames(rec)
    t2 = time.perf_counter()
    kg = jaxsimp.kg_error(frames, dec)
    _, chunks = unpack(data)
    face_bytes = sum(len(c.payload) + 10 for c in chunks if c.type == _container.FACES)
    f, v = frames.shape[:2]
    return dict(
        bpvf=8 * len(data) / (f * v),
        bpvf_nf=8 * (len(data) - face_bytes) / (f * v),
        kg=kg,
        enc=t1 - t0,
        dec=t2 - t1,
        affine=rec.params.get("affine"),
        k=rec.n_bases,
    )


def similarity_horse(frames):
    """horse-gallop under a smooth rotation, translation and uniform scale (thesis fig. 5.5)."""
    f = frames.shape[0]
    t = np.linspace(0.0, 1.0, f)
    angle = 1.2 * np.sin(2 * np.pi * t)
    c, s = np.cos(angle), np.sin(angle)
    rot = np.zeros((f, 3, 3))
    rot[:, 0, 0], rot[:, 0, 2], rot[:, 1, 1], rot[:, 2, 0], rot[:, 2, 2] = c, s, 1, -s, c
    scale = 1.0 + 0.4 * np.sin(np.pi * t)
    shift = np.stack([3.0 * t, 0.5 * np.sin(2 * np.pi * t), -2.0 * t], 1)
    centre = frames.mean((0, 1))
    return (
        np.einsum("fij,fvj->fvi", rot * scale[:, None, None], frames - centre)
        + centre
        + shift[:, None]
    ).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    default = (
        pathlib.Path(
            os.environ.get(
                "JAXSIMP_DATA", pathlib.Path(__file__).parents[1] / ".." / "shared" / "data"
            )
        )
        / "anim"
    )
    ap.add_argument(
        "--data", default=str(default), help="folder of animation .npz files (default: %(default)s)"
    )
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--no-draco", action="store_true")
    ap.add_argument("--targets", nargs="*", type=float, default=[1.0, 0.5, 0.1])
    ap.add_argument(
        "--peers-from",
        metavar="DIR",
        help="reuse the peer results a previous run saved in DIR/peers_NAME.json "
        "(the table then says so); by default the peers run here",
    )
    args = ap.parse_args()
    from threadpoolctl import threadpool_info

    print("BLAS threads:", sorted({i["num_threads"] for i in threadpool_info()}))
    files = sorted(pathlib.Path(args.data).glob("*.npz"))
    names = [p.stem for p in files if args.only is None or p.stem in args.only]
    if not names:
        ap.error(f"no animation .npz files in {args.data}")
    use = [p for p in peers.PEERS if not (args.no_draco and p.name == "draco")]
    header = f"{'sequence':16s} {'KG%':>5s} {'ours':>6s} {'-faces':>6s} " + " ".join(
        f"{p.name:>10s}" for p in use
    )
    header += (
        f" {'best':>6s} {'ratio':>6s} {'r-faces':>7s} {'issue':>6s} {'enc s':>6s} {'dec s':>6s}"
    )
    rows, curves = [header], {}
    for name in names:
        d = np.load(pathlib.Path(args.data) / f"{name}.npz")
        x, faces = d["vertices"], d["faces"]
        cache = pathlib.Path(args.peers_from or OUT) / f"peers_{name}.json"
        saved = json.loads(cache.read_text()) if args.peers_from else {}
        states = {} if args.peers_from else {p.name: p.prepare(x, faces) for p in use}
        results = {}
        curves[name] = {"ours": [], "ours -faces": [], **{p.name: [] for p in use}}
        for t in args.targets:
            o = ours(x, faces, t)
            assert o["kg"] <= t, (name, t, o)
            curves[name]["ours"].append((o["kg"], o["bpvf"]))
            curves[name]["ours -faces"].append((o["kg"], o["bpvf_nf"]))
            cells, best = [], np.inf
            for p in use:
                key = f"{p.name}@{t}"
                r = (
                    saved[key]
                    if args.peers_from
                    else peers.cheapest(p, states[p.name], x, t, iters=10)
                )
                results[key] = r
                bp = np.inf if r is None else 8 * r[0] / (x.shape[0] * x.shape[1])
                if r is not None:
                    curves[name][p.name].append((r[1], bp))
                cells.append(f"{bp:10.2f}" if np.isfinite(bp) else f"{'-':>10s}")
                best = min(best, bp)
            issue = dict(zip((0.5, 0.1), ISSUE_BEST.get(name, (np.nan, np.nan)))).get(t, np.nan)
            ref = np.nanmin([best, issue])
            rows.append(
                f"{name:16s} {t:5.2f} {o['bpvf']:6.2f} {o['bpvf_nf']:6.2f} "
                + " ".join(cells)
                + f" {best:6.2f} {o['bpvf_nf'] / ref:6.3f} {o['bpvf'] / ref:7.3f} {issue:6.2f}"
                f" {o['enc']:6.1f} {o['dec']:6.2f}"
            )
            print(rows[-1], f"  (kg {o['kg']:.3f}, affine {o['affine']}, k {o['k']})", flush=True)
        if not args.peers_from:
            OUT.mkdir(exist_ok=True)
            cache.write_text(json.dumps(results))
    note = (
        f" (peers reused from {args.peers_from})"
        if args.peers_from
        else " (peers run in this process)"
    )
    print(
        "\n".join(
            [
                "",
                "ratio: ours without FACES / min(best peer here, issue's best); r-faces: whole file"
                + note,
            ]
            + rows
        )
    )
    if "horse-gallop" in names:
        headline(pathlib.Path(args.data) / "horse-gallop.npz")
    plot(curves)


def headline(path):
    """Thesis fig. 5.5: PCA vs affine + PCA under global similarity motion."""
    d = np.load(path)
    x = similarity_horse(d["vertices"])
    print("\nhorse-gallop + similarity transform (thesis fig. 5.5), bpvf at KG 0.5 %:")
    for label, peer in (
        ("per-axis PCA, 12 bit + zstd", peers.PEERS[2]),
        ("affine + per-axis PCA, 12 bit + zstd", peers.PEERS[1]),
    ):
        r = peers.cheapest(peer, peer.prepare(x, d["faces"]), x, 0.5)
        print(f"  {label:40s} {'-' if r is None else f'{8 * r[0] / x.shape[0] / x.shape[1]:6.2f}'}")
    for label, aff in (("apca, affine off", False), ("apca, affine decided by R-D", True)):
        data = apca.encode(x, faces=d["faces"], kg=0.5, affine=aff)
        rec = apca.decode(data)
        kg = jaxsimp.kg_error(x, apca.decode_frames(rec))
        print(
            f"  {label:40s} {8 * len(data) / x.shape[0] / x.shape[1]:6.2f}  "
            f"(kg {kg:.3f}, affine {rec.params.get('affine')})"
        )


def plot(curves):
    try:
        import matplotlib
    except ModuleNotFoundError:
        print("plot skipped: matplotlib is not installed (pip install -e '.[bench]')")
        return

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    OUT.mkdir(exist_ok=True)
    for name, series in curves.items():
        fig, ax = plt.subplots(figsize=(6, 4))
        for label, pts in series.items():
            if pts:
                kg, bp = zip(*sorted(pts))
                ax.plot(bp, kg, "o-" if label.startswith("ours") else ".--", label=label)
        ax.set_xlabel("bits per vertex per frame")
        ax.set_ylabel("KG error (%)")
        ax.set_yscale("log")
        ax.set_title(name)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(OUT / f"rd_{name}.png", dpi=110)
        plt.close(fig)
    print(f"plots: {OUT}/rd_*.png")


if __name__ == "__main__":
    main()
