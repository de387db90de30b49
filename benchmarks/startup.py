"""Start-up costs of the `apca` and `jaxsimp` commands in fresh processes (the issue's targets).

    python benchmarks/startup.py [--repo PATH] [--repeat 7] [--json OUT]

A command-line tool is felt by its start-up, not its kernels: these are the issue's start-up
targets, each timed as the minimum wall time over N fresh processes (N >= 5):

1. `python -c "import apca"`: <= 0.5 s.
2. `python -c "import jaxsimp"`: <= 1.2 x `python -c "import jax"` alone.
3. `apca info F.apca`: <= 0.6 s.
4. `apca decode F.apca -o OUT.npz`: <= 0.5 s above the in-process decode
   (`apca.decode_frames(apca.read(F))`, best of 5 after a warm-up, in this process).
5. `jaxsimp reconstruct IN.npz -o OUT.ply --ratio 0.1 --quiet` on an 11,000-point cloud, the
   first call (fresh, empty JAXSIMP_CACHE_DIR) and the second identical call: the second
   <= 2 x the in-process steady time of the same pipeline (best of 3 after a warm-up).

The import rows also give the number of modules loaded, and the table says which of jax,
numba, pxr, trimesh and scipy `import apca` pulls in. F.apca is chickenCrossing
(DATA/anim/chickenCrossing.npz) encoded at KG 0.5, or `jaxsimp.procedural_animation` when the
data folder is absent; the cloud is DATA/points/bunny.npz subsampled to 11,000 points with
seed 0, or a synthetic noisy sphere. DATA is REPO/../shared/data unless JAXSIMP_DATA is set.

Subprocesses run the console scripts beside sys.executable (else `python -m apca` /
`python -m jaxsimp`) in a temporary folder, with OPENBLAS_NUM_THREADS=1 and
PYTHONPATH=REPO:REPO/codec, so that `--repo` can measure another checkout with this script;
the in-process timings import the same checkout.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import subprocess
import sys
import tempfile
import time

# Two OpenBLAS threads ran 20-40x slower than one on these 2-core machines.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
HEAVY_MODULES = ("jax", "numba", "pxr", "trimesh", "scipy")
CLOUD_POINTS = 11_000
RATIO = 0.1
KG = 0.5


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Time the start-up of `import apca`, `import jaxsimp`, `apca info`, "
        "`apca decode` and `jaxsimp reconstruct` in fresh processes against the issue's targets.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument(
        "--repo",
        type=pathlib.Path,
        default=ROOT,
        help="checkout to measure (its jaxsimp/ and codec/apca/ go on PYTHONPATH)",
    )
    p.add_argument(
        "--repeat",
        type=int,
        default=7,
        metavar="N",
        help="fresh processes per row (the minimum is reported), >= 5",
    )
    p.add_argument("--json", metavar="OUT", help="also write the figures as JSON to OUT")
    args = p.parse_args(argv)
    if args.repeat < 5:
        p.error(f"--repeat must be >= 5, got {args.repeat}")
    args.repo = args.repo.resolve()
    if not (args.repo / "jaxsimp").is_dir() or not (args.repo / "codec" / "apca").is_dir():
        p.error(f"--repo {args.repo} has no jaxsimp/ and codec/apca/")
    return args


def data_dir(repo: pathlib.Path) -> pathlib.Path:
    """The shared data folder: JAXSIMP_DATA, else REPO/../shared/data (as tests/conftest.py)."""
    return pathlib.Path(os.environ.get("JAXSIMP_DATA", repo / ".." / "shared" / "data"))


def subprocess_env(repo: pathlib.Path) -> dict[str, str]:
    env = dict(os.environ)
    env["OPENBLAS_NUM_THREADS"] = "1"
    env["PYTHONPATH"] = os.pathsep.join([str(repo), str(repo / "codec")])
    return env


def console_script(name: str) -> list[str]:
    """The installed console script beside sys.executable, else `python -m name`."""
    script = pathlib.Path(sys.executable).parent / name
    return [str(script)] if script.is_file() else [sys.executable, "-m", name]


def run_checked(cmd: list[str], env: dict[str, str], cwd: pathlib.Path) -> str:
    """Run `cmd`, return its stdout; a failure raises with the command's stderr."""
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    return proc.stdout


def wall_time(cmd: list[str], env: dict[str, str], cwd: pathlib.Path) -> float:
    """Wall seconds of one fresh process running `cmd`."""
    start = time.perf_counter()
    run_checked(cmd, env, cwd)
    return time.perf_counter() - start


def min_wall_time(cmd: list[str], env: dict[str, str], cwd: pathlib.Path, repeat: int) -> float:
    return min(wall_time(cmd, env, cwd) for _ in range(repeat))


def best_time(fn, repeat: int) -> float:
    """Best of `repeat` calls of `fn` after one warm-up call."""
    fn()
    best = float("inf")
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best


def import_repo(repo: pathlib.Path):
    """Import apca and jaxsimp from `repo` (ahead of any installed copy)."""
    sys.path[:0] = [str(repo), str(repo / "codec")]
    import apca
    import jaxsimp

    return apca, jaxsimp


def make_animation_file(apca, jaxsimp, data: pathlib.Path, path: pathlib.Path) -> str:
    """Encode the test animation to `path`; returns a description of its source."""
    source = data / "anim" / "chickenCrossing.npz"
    if source.is_file():
        with np.load(source, allow_pickle=False) as z:
            frames, faces = z["vertices"], z["faces"]
        name = f"chickenCrossing ({source})"
    else:
        frames, faces = jaxsimp.procedural_animation(n_frames=120)
        name = "jaxsimp.procedural_animation(n_frames=120)"
    apca.write(path, apca.encode(frames, faces=faces, kg=KG))
    return f"{name}, {frames.shape[0]} frames x {frames.shape[1]} vertices, KG {KG}"


def sphere_cloud(n: int) -> np.ndarray:
    """`n` points on a unit sphere (Fibonacci spiral) with 0.5 % radial noise, seed 0."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    unit = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    radius = 1.0 + 0.005 * np.random.default_rng(0).standard_normal((n, 1))
    return (unit * radius).astype(np.float32)


def make_point_file(data: pathlib.Path, path: pathlib.Path) -> str:
    """Write the 11,000-point cloud (points only) to `path`; returns its source."""
    source = data / "points" / "bunny.npz"
    if source.is_file():
        with np.load(source, allow_pickle=False) as z:
            points = z["points"]
        keep = np.random.default_rng(0).choice(len(points), CLOUD_POINTS, replace=False)
        points, name = points[keep], f"bunny ({source}) subsampled, seed 0"
    else:
        points, name = sphere_cloud(CLOUD_POINTS), "synthetic noisy sphere"
    np.savez(path, points=points.astype(np.float32))
    return f"{name}, {len(points)} points"


def import_figures(module: str, env, cwd, repeat: int) -> dict:
    wall = min_wall_time([sys.executable, "-c", f"import {module}"], env, cwd, repeat)
    count = run_checked(
        [sys.executable, "-c", f"import sys, {module}; print(len(sys.modules))"], env, cwd
    )
    return {"wall_s": wall, "modules": int(count)}


def heavy_imports(env, cwd) -> list[str]:
    """Which of HEAVY_MODULES `import apca` loads."""
    code = f"import sys, apca; print(' '.join(m for m in {HEAVY_MODULES!r} if m in sys.modules))"
    return run_checked([sys.executable, "-c", code], env, cwd).split()


def in_process_decode(apca, path: pathlib.Path) -> float:
    return best_time(lambda: apca.decode_frames(apca.read(path)), repeat=5)


def in_process_reconstruct(cloud: pathlib.Path, out: pathlib.Path) -> float:
    """Steady time of `jaxsimp reconstruct IN -o OUT.ply --ratio 0.1 --quiet` run in this
    process through the CLI's own entry point, so it follows whatever the CLI's defaults are
    (the cloud has no faces, so no error report)."""
    import jaxsimp._cli

    args = ["reconstruct", str(cloud), "-o", str(out), "--ratio", str(RATIO), "--quiet"]
    return best_time(lambda: jaxsimp._cli.main(args), repeat=3)


def reconstruct_calls(cloud, out, env, cwd, repeat: int) -> tuple[float, float]:
    """Min over `repeat` fresh, empty JAXSIMP_CACHE_DIRs of the first and second CLI call."""
    cmd = console_script("jaxsimp") + [
        "reconstruct",
        str(cloud),
        "-o",
        str(out),
        "--ratio",
        str(RATIO),
        "--quiet",
    ]
    first, second = [], []
    for _ in range(repeat):
        cache_env = dict(env, JAXSIMP_CACHE_DIR=tempfile.mkdtemp(prefix="cache-", dir=cwd))
        first.append(wall_time(cmd, cache_env, cwd))
        second.append(wall_time(cmd, cache_env, cwd))
    return min(first), min(second)


def repo_commit(repo: pathlib.Path) -> str:
    proc = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    return proc.stdout.strip() if proc.returncode == 0 else "unknown"


def measure(args: argparse.Namespace) -> dict:
    repo, repeat = args.repo, args.repeat
    env = subprocess_env(repo)
    data = data_dir(repo)
    with tempfile.TemporaryDirectory(prefix="startup-") as tmp:
        cwd = pathlib.Path(tmp)
        apca, jaxsimp = import_repo(repo)
        apca_file, cloud = cwd / "F.apca", cwd / "IN.npz"
        animation = make_animation_file(apca, jaxsimp, data, apca_file)
        points = make_point_file(data, cloud)

        imports = {m: import_figures(m, env, cwd, repeat) for m in ("apca", "jax", "jaxsimp")}
        heavy = heavy_imports(env, cwd)
        info = min_wall_time(console_script("apca") + ["info", str(apca_file)], env, cwd, repeat)
        decode_cmd = console_script("apca") + ["decode", str(apca_file), "-o", str(cwd / "O.npz")]
        decode = min_wall_time(decode_cmd, env, cwd, repeat)
        decode_in = in_process_decode(apca, apca_file)
        first, second = reconstruct_calls(cloud, cwd / "OUT.ply", env, cwd, repeat)
        steady = in_process_reconstruct(cloud, cwd / "steady.ply")
    return {
        "imports": imports,
        "apca_imports": heavy,
        "info_s": info,
        "decode_s": decode,
        "decode_in_process_s": decode_in,
        "reconstruct_first_s": first,
        "reconstruct_second_s": second,
        "reconstruct_in_process_s": steady,
        "animation": animation,
        "points": points,
    }


def table_rows(m: dict) -> list[dict]:
    """One dict per table row: name, wall, modules, derived figure, target, passed."""
    imp = m["imports"]
    jax_ratio = imp["jaxsimp"]["wall_s"] / imp["jax"]["wall_s"]
    over = m["decode_s"] - m["decode_in_process_s"]
    steady = m["reconstruct_in_process_s"]
    first_x, second_x = m["reconstruct_first_s"] / steady, m["reconstruct_second_s"] / steady
    return [
        dict(
            name="import apca",
            wall=imp["apca"]["wall_s"],
            modules=imp["apca"]["modules"],
            derived="",
            target="<= 0.50 s",
            passed=imp["apca"]["wall_s"] <= 0.5,
        ),
        dict(
            name="import jax",
            wall=imp["jax"]["wall_s"],
            modules=imp["jax"]["modules"],
            derived="(reference)",
            target="",
            passed=None,
        ),
        dict(
            name="import jaxsimp",
            wall=imp["jaxsimp"]["wall_s"],
            modules=imp["jaxsimp"]["modules"],
            derived=f"{jax_ratio:.2f} x jax",
            target="<= 1.20 x jax",
            passed=jax_ratio <= 1.2,
        ),
        dict(
            name="apca info F.apca",
            wall=m["info_s"],
            modules=None,
            derived="",
            target="<= 0.60 s",
            passed=m["info_s"] <= 0.6,
        ),
        dict(
            name="apca decode F.apca -o OUT.npz",
            wall=m["decode_s"],
            modules=None,
            derived=f"+{over:.2f} s over {m['decode_in_process_s'] * 1e3:.0f} ms",
            target="<= +0.50 s",
            passed=over <= 0.5,
        ),
        dict(
            name="jaxsimp reconstruct, 1st (cold)",
            wall=m["reconstruct_first_s"],
            modules=None,
            derived=f"{first_x:.1f} x in-process",
            target="",
            passed=None,
        ),
        dict(
            name="jaxsimp reconstruct, 2nd call",
            wall=m["reconstruct_second_s"],
            modules=None,
            derived=f"{second_x:.1f} x in-process",
            target="<= 2.0 x in-process",
            passed=second_x <= 2.0,
        ),
        dict(
            name="  in-process steady pipeline",
            wall=steady,
            modules=None,
            derived="(reference)",
            target="",
            passed=None,
        ),
    ]


def format_report(meta: dict, m: dict, rows: list[dict]) -> str:
    lines = [
        f"repo {meta['repo']} (commit {meta['commit']}), python {meta['python']}, "
        f"{meta['cpus']} CPUs, OPENBLAS_NUM_THREADS=1",
        f"min of {meta['repeat']} fresh processes per row; "
        f"load average {meta['load_before']} before, {meta['load_after']} after",
        f"F.apca: {m['animation']}",
        f"IN.npz: {m['points']}",
        "",
        f"{'row':<34} {'wall s':>7} {'modules':>8}  {'derived':<24} {'target':<20} result",
    ]
    lines.append("-" * len(lines[-1]))
    for r in rows:
        modules = "" if r["modules"] is None else str(r["modules"])
        result = "" if r["passed"] is None else ("pass" if r["passed"] else "FAIL")
        lines.append(
            f"{r['name']:<34} {r['wall']:>7.3f} {modules:>8}  {r['derived']:<24} "
            f"{r['target']:<20} {result}".rstrip()
        )
    loaded = ", ".join(m["apca_imports"]) or "none"
    lines += ["", f"`import apca` loads: {loaded} (of {', '.join(HEAVY_MODULES)})"]
    return "\n".join(lines)


def load_average() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    meta = {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "repo": str(args.repo),
        "commit": repo_commit(args.repo),
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "repeat": args.repeat,
        "load_before": load_average(),
    }
    figures = measure(args)
    meta["load_after"] = load_average()
    rows = table_rows(figures)
    print(format_report(meta, figures, rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "figures": figures, "rows": rows}, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
