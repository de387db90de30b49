"""The JavaScript decoder (codec/js, Node) against the Python decoder, full decode from bytes.

    OPENBLAS_NUM_THREADS=1 python benchmarks/js_decode.py [--data ../shared/data/anim] [--kg 0.5]
        [--rounds 3] [--repeat 5] [--out benchmarks/results/js_decode.txt] [--keep DIR]

Each clip is encoded with the `apca encode --kg` CLI into a temporary folder (or into --keep DIR,
where files already there are reused: the encode takes minutes). Mvf/s = million
vertex-frames per second from the compressed bytes in memory to float32 [F, V, 3]: Python is
`apca.decode_frames(apca.decode(data))`, JS is `decodeFrames(decodeModel(bytes))` in one Node
process (codec/js/bench.mjs, after 3 warm-up decodes of every file). A/B alternate for --rounds
rounds, best of --repeat each; the figure is the best over all rounds. Both outputs are checked to
agree within 1e-6 of the bounding-box diagonal. Target (issue 15): JS >= 0.25 x Python.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "codec")]

import apca  # noqa: E402
import jaxsimp  # noqa: E402

JS = ROOT / "codec" / "js"


def _python_best(data: bytes, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        apca.decode_frames(apca.decode(data))
        best = min(best, time.perf_counter() - t0)
    return best


def _js_best(files: list[pathlib.Path], repeat: int) -> dict[str, dict]:
    run = subprocess.run(
        ["node", str(JS / "bench.mjs"), "--repeat", str(repeat), *map(str, files)],
        capture_output=True,
        text=True,
        check=True,
    )
    return {(d := json.loads(line))["file"]: d for line in run.stdout.splitlines()}


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "anim"))
    parser.add_argument("--kg", type=float, default=0.5, help="target KG error in percent")
    parser.add_argument("--rounds", type=int, default=3, help="A/B rounds (default 3)")
    parser.add_argument("--repeat", type=int, default=5, help="best of N per round (default 5)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "js_decode.txt"))
    parser.add_argument("--keep", help="folder for the encoded clips, reused when present")
    args = parser.parse_args()
    clips = sorted(pathlib.Path(args.data).glob("*.npz"))
    if not clips:
        sys.exit(f"no .npz animations under {args.data}")
    with tempfile.TemporaryDirectory() as tmp:
        folder = pathlib.Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        files = []
        for clip in clips:
            out = folder / f"{clip.stem}_kg{args.kg:g}.apca"
            files.append(out)
            if out.exists():
                continue
            subprocess.run(
                [sys.executable, "-m", "apca", "encode", str(clip), "-o", str(out)]
                + ["--kg", str(args.kg)],
                check=True,
                env={**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{ROOT / 'codec'}"},
                stdout=subprocess.DEVNULL,
            )
        datas = {f.name: f.read_bytes() for f in files}
        for f in files:  # the two decoders agree
            want = apca.decode_frames(apca.decode(datas[f.name]))
            js = pathlib.Path(tmp) / f"{f.stem}.f32"
            subprocess.run(["node", str(JS / "cli.mjs"), "decode", str(f), str(js)], check=True)
            got = np.fromfile(js, np.float32).reshape(want.shape)
            err = float(np.abs(got - want).max()) / jaxsimp.bbox_diagonal(want)
            if err > 1e-6:
                sys.exit(f"{f.name}: JS and Python frames differ by {err:.2e} of the diagonal")
        py = {name: float("inf") for name in datas}
        js = {}
        for _ in range(args.rounds):
            for name, data in datas.items():
                py[name] = min(py[name], _python_best(data, args.repeat))
            for name, d in _js_best(files, args.repeat).items():
                if name not in js or d["full_s"] < js[name]["full_s"]:
                    js[name] = d
    header = (
        f"{'clip':<16} {'F':>5} {'V':>6} {'codec':>5} {'bytes':>8} {'python s':>9} {'py Mvf/s':>8} "
        f"{'js s':>8} {'js Mvf/s':>8} {'js/py':>6} {'js model s':>10} {'js frames s':>11}"
    )
    node = subprocess.run(["node", "--version"], capture_output=True, text=True).stdout.strip()
    lines = [
        f"$ OPENBLAS_NUM_THREADS=1 python benchmarks/js_decode.py --kg {args.kg} "
        f"--rounds {args.rounds} --repeat {args.repeat}",
        f"# {time.strftime('%Y-%m-%d')}, {platform.machine()} {os.cpu_count()}-core CPU, "
        f"node {node}"
        f", load average {os.getloadavg()[0]:.1f} (a shared machine)",
        header,
        "-" * len(header),
    ]
    ratios = []
    for name in datas:
        d = js[name]
        vf = d["F"] * d["V"] / 1e6
        ratios.append(py[name] / d["full_s"])
        clip = name.removesuffix(f"_kg{args.kg:g}.apca")
        lines.append(
            f"{clip:<16} {d['F']:>5} {d['V']:>6} {d['entropy']:>5} "
            f"{d['bytes']:>8} {py[name]:>9.4f} {vf / py[name]:>8.2f} {d['full_s']:>8.4f} "
            f"{vf / d['full_s']:>8.2f} {ratios[-1]:>6.2f} {d['model_s']:>10.4f} "
            f"{d['frames_s']:>11.4f}"
        )
    lines.append(
        f"JS/Python throughput: min {min(ratios):.2f}x, target >= 0.25x: "
        f"{'met' if min(ratios) >= 0.25 else 'NOT met'}"
    )
    text = "\n".join(lines) + "\n"
    print(text, end="")
    pathlib.Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
