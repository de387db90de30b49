"""Batches on Dask (apca.encode_many) against one `apca encode` process per clip, and the
training data source (apca.Dataset) in padded batches.

Table 1: a library of procedural clips of varied size (jaxsimp.procedural_animation: 16..120
frames, 36..384 vertices, written as .npz to a temporary folder) encoded at KG 0.5 %: clips/s
of `apca.encode_many` on a new LocalCluster of 1 and of 2 worker processes (the whole call:
cluster start and each worker's imports and compiles included; with `--warm`, on a cluster
already up whose workers have each encoded one clip, as a pipeline that keeps its cluster sees
it; runs alternate, best of `--repeats`), and of one `python -m apca encode` process per clip,
timed on a subset and extrapolated per clip (its persistent JAX compilation cache warmed by one
untimed process first, as a user's would be). The outputs are checked: both Dask runs and the
per-clip processes write the same bytes.
Table 2: apca.Dataset over the files of ../shared/data/anim/ encoded at KG 0.5 %: padded
batches of 8 windows of `--window` frames per second, on one core (sched_setaffinity), in a
plain loop over shuffled epochs and through grain's MapDataset, after a first epoch that fills
the Dataset's cache of decoded records; wall-clock rate and rate per CPU second of the process
(the machine is shared: the second is what one free core would give).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/batch.py [--clips 200]
        [--subset 8] [--repeats 2] [--data DIR] [--window 32] [--warm]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path[:0] = [
    str(pathlib.Path(__file__).parents[1]),
    str(pathlib.Path(__file__).parents[1] / "codec"),
]

import numpy as np  # noqa: E402

import apca  # noqa: E402
import jaxsimp  # noqa: E402

KG = 0.5
ROOT = pathlib.Path(__file__).parents[1]


def load() -> str:
    return " ".join(pathlib.Path("/proc/loadavg").read_text().split()[:3])


def make_library(folder: pathlib.Path, n: int) -> list[pathlib.Path]:
    folder.mkdir()
    rng = np.random.default_rng(0)
    paths = []
    for i in range(n):
        frames, faces = jaxsimp.procedural_animation(
            n_frames=int(rng.integers(16, 121)),
            rings=int(rng.integers(6, 25)),
            segments=int(rng.integers(6, 17)),
            shear=float(rng.uniform(0, 0.2)),
            seed=i,
        )
        paths.append(folder / f"clip{i:03d}.npz")
        apca.write_animation(paths[-1], frames, faces=faces, fps=24.0)
    return paths


def per_process(paths: list[pathlib.Path], out: pathlib.Path) -> tuple[float, float]:
    """Wall and CPU seconds for one `apca encode` process per clip."""
    env = {**os.environ, "PYTHONPATH": f"{ROOT}:{ROOT / 'codec'}"}
    c0 = os.times()
    t0 = time.perf_counter()
    for p in paths:
        subprocess.run(
            [sys.executable, "-m", "apca", "encode", str(p), "-o", str(out / f"{p.stem}.apca")]
            + ["--kg", str(KG)],
            check=True,
            capture_output=True,
            env=env,
        )
    c1 = os.times()
    cpu = c1.children_user + c1.children_system - c0.children_user - c0.children_system
    return time.perf_counter() - t0, cpu


def dask_run(paths: list[pathlib.Path], out: pathlib.Path, workers: int) -> tuple[float, ...]:
    """Wall seconds of encode_many, the sum of its tasks' seconds, and its workers' CPU
    seconds (children's CPU time: the worker processes are reaped when the cluster closes)."""
    c0 = os.times()
    t0 = time.perf_counter()
    result = apca.encode_many(paths, out, workers=workers, kg=KG)
    seconds = time.perf_counter() - t0
    c1 = os.times()
    return _checked(result, seconds, c0, c1)


def warm_run(paths: list[pathlib.Path], out: pathlib.Path, workers: int) -> tuple[float, ...]:
    """As `dask_run`, on a cluster that is already up with its workers warm (imports and
    compiled kernels: one untimed clip per worker first), as a pipeline that keeps a Dask
    cluster for many batches sees it. Workers' CPU covers the timed batch only."""
    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
    ):
        apca.encode_many(paths[:workers], out.with_name(out.name + "-warm"), client=client, kg=KG)

        def cpu() -> float:
            times = client.run(lambda: sum(os.times()[:2]))
            return sum(times.values())

        cpu0 = cpu()
        t0 = time.perf_counter()
        result = apca.encode_many(paths, out, client=client, kg=KG)
        seconds = time.perf_counter() - t0
        return seconds, _task_seconds(result), cpu() - cpu0


def _checked(result, seconds, c0, c1) -> tuple[float, ...]:
    cpu = c1.children_user + c1.children_system - c0.children_user - c0.children_system
    return seconds, _task_seconds(result), cpu


def _task_seconds(result) -> float:
    if result.failed:
        raise SystemExit(f"failed clips: {result.failed[:3]}")
    return sum(c["seconds"] for c in result.clips)


def same_bytes(a: pathlib.Path, b: pathlib.Path, names: list[str]) -> bool:
    return all((a / n).read_bytes() == (b / n).read_bytes() for n in names)


def throughput(args, tmp: pathlib.Path) -> None:
    paths = make_library(tmp / "in", args.clips)
    sizes = [apca.read_animation_header(p) for p in paths]
    vf = np.array([h.n_frames * h.n_vertices for h in sizes])
    print(
        f"library: {len(paths)} clips, {sum(h.n_frames for h in sizes)} frames, V "
        f"{min(h.n_vertices for h in sizes)}..{max(h.n_vertices for h in sizes)}, F "
        f"{min(h.n_frames for h in sizes)}..{max(h.n_frames for h in sizes)}, "
        f"{12 * vf.sum() / 2**20:.1f} MiB of float32 frames"
    )
    print(f"load average before: {load()}")
    best: dict[int, float] = {}
    best_cpu: dict[int, float] = {}
    run = warm_run if args.warm else dask_run
    for r in range(args.repeats):
        for workers in (1, 2) if r % 2 == 0 else (2, 1):
            out = tmp / f"dask{workers}-{r}"
            s, tasks, cpu = run(paths, out, workers)
            best[workers] = min(best.get(workers, s), s)
            best_cpu[workers] = min(best_cpu.get(workers, cpu), cpu)
            print(
                f"  run {r}: {workers} worker(s) {s:.1f} s; tasks {tasks:.1f} s in all "
                f"(mean {tasks / len(paths) * 1e3:.0f} ms, {tasks / s:.2f} running at once); "
                f"workers' CPU {cpu:.1f} s (load {load()})",
                flush=True,
            )
    names = [f"{p.stem}.apca" for p in paths]
    assert same_bytes(tmp / "dask1-0", tmp / "dask2-0", names), "1 and 2 workers differ"
    subset = paths[: args.subset]
    (tmp / "warm").mkdir()
    per_process(paths[-1:], tmp / "warm")  # fills the persistent compilation cache
    (tmp / "proc").mkdir()
    s_proc, cpu_proc = per_process(subset, tmp / "proc")
    assert same_bytes(tmp / "proc", tmp / "dask1-0", [f"{p.stem}.apca" for p in subset])
    rate = {w: len(paths) / s for w, s in best.items()}
    rate_proc = len(subset) / s_proc
    print(f"load average after: {load()}")
    print()
    print(f"Table 1: encode at KG {KG} %, {len(paths)} clips (outputs identical in every mode)")
    print(f"{'mode':<44} {'seconds':>9} {'clips/s':>9} {'vs 1 process/clip':>18}")
    print(
        f"{'1 apca encode process per clip':<44} "
        f"{s_proc / len(subset) * len(paths):>9.1f} {rate_proc:>9.2f} {1.0:>17.1f}×"
        f"   (timed on {len(subset)} clips: {s_proc:.1f} s, extrapolated per clip)"
    )
    warm = ", warm" if args.warm else ""
    for w in (1, 2):
        print(
            f"{f'encode_many, LocalCluster of {w} worker(s){warm}':<44} {best[w]:>9.1f} "
            f"{rate[w]:>9.2f} {rate[w] / rate_proc:>17.1f}×"
        )
    print(f"2 workers / 1 worker: {rate[2] / rate[1]:.2f}×   (target >= 1.7×)")
    print(f"1 worker / 1 process per clip: {rate[1] / rate_proc:.1f}×   (target >= 5×)")
    # The machine is shared: the CPU a process gets is its share, not a core. CPU seconds say
    # what the work costs, and a worker per free core would take its share of them.
    per_clip = {w: best_cpu[w] / len(paths) for w in (1, 2)}
    print(
        f"CPU seconds per clip: 1 process per clip {cpu_proc / len(subset):.2f}, encode_many "
        f"with 1 worker {per_clip[1]:.3f}, with 2 workers {per_clip[2]:.3f} (workers' CPU, "
        f"start-up included): {cpu_proc / len(subset) / per_clip[1]:.1f}× less CPU per clip "
        "for 1 worker than 1 process per clip"
    )
    print(
        f"with a free core per worker (wall = workers' CPU / workers): 2 workers / 1 worker "
        f"≈ {best_cpu[1] / (best_cpu[2] / 2):.2f}× (an estimate, not a measurement)"
    )


def dataset(args, tmp: pathlib.Path) -> None:
    data = pathlib.Path(args.data)
    clips = sorted(data.glob("*.npz"))
    if not clips:
        print(f"Table 2 skipped: no .npz in {data}")
        return
    out = tmp / "anim"
    result = apca.encode_many(clips, out, workers=2, kg=KG)
    if result.failed:
        raise SystemExit(f"failed clips: {result.failed}")
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    import grain.python as grain

    print()
    shapes = ", ".join(f"{c['frames']}×{c['vertices']}" for c in result.clips)
    print(
        f"Table 2: apca.Dataset over {len(clips)} clips of {data} at KG {KG} % "
        f"({shapes} frames × "
        f"vertices), batches of {args.batch} windows of {args.window} frames, one core "
        f"(load {load()})"
    )
    print(
        f"{'path':<36} {'items':>6} {'batch shape':>16} {'batches/s':>10} {'per CPU s':>10} "
        f"{'windows/s':>10}"
    )
    ds = apca.Dataset(out, frames=args.window, shuffle=True, seed=0)
    t0 = time.perf_counter()
    for i in range(len(ds)):  # reads and entropy-decodes each file once: the cache
        ds[i]
    print(f"(first epoch, reading the {len(clips)} files: {time.perf_counter() - t0:.1f} s)")
    source = grain.MapDataset.source(ds)
    rows = (
        ("plain loop: Dataset.batches", lambda epoch: ds.batches(args.batch, epoch=epoch)),
        (
            "grain MapDataset.shuffle().batch()",
            lambda epoch: source.shuffle(seed=epoch).batch(args.batch, batch_fn=ds.collate),
        ),
    )
    for label, epochs in rows:
        n, windows, epoch = 0, 0, 0
        t0, c0 = time.perf_counter(), time.process_time()
        while time.perf_counter() - t0 < args.seconds:
            for batch in epochs(epoch):
                n += 1
                windows += int(batch["mask"].any(axis=(1, 2)).sum())
            epoch += 1
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        shape = "×".join(str(s) for s in batch["frames"].shape[1:])
        print(
            f"{label:<36} {len(ds):>6} {f'B×{shape}':>16} {n / wall:>10.1f} {n / cpu:>10.1f} "
            f"{windows / wall:>10.0f}"
        )
    print(
        "batches/s: wall clock; per CPU s: batches per second of this process's CPU time (what "
        "it delivers with the core to itself); every batch is padded to 8 windows (the last of an "
        "epoch holds fewer)"
    )
    print("target: >= 20 padded batches of 8 windows per second on one core")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--clips", type=int, default=200)
    p.add_argument("--subset", type=int, default=8, help="clips timed one process each")
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "anim"))
    p.add_argument("--window", type=int, default=32)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--seconds", type=float, default=5.0, help="per Dataset row")
    p.add_argument("--only", choices=("throughput", "dataset"))
    p.add_argument(
        "--warm",
        action="store_true",
        help="time encode_many on a cluster already started and warmed (default: the whole call)",
    )
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        tmp = pathlib.Path(folder)
        if args.only != "dataset":
            throughput(args, tmp)
        if args.only != "throughput":
            dataset(args, tmp)


if __name__ == "__main__":
    main()
