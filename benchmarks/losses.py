"""JAX losses and device kNN: time, peak memory and agreement with host baselines, one process.

    OPENBLAS_NUM_THREADS=1 python benchmarks/losses.py          # tables to stdout
    OPENBLAS_NUM_THREADS=1 python benchmarks/losses.py --save   # and results/losses.txt
    options: --chamfer-n 100000 --knn-n 2000,10000,30000 --repeat 3

1. chamfer_distance of two N-point clouds (float32, unit cube, default tile 1024), by the
   tiled device search and by the cKDTree callback (`method="kdtree"`): compile time (first
   call minus steady), steady time of the loss and of loss + gradient, and the
   peak resident memory of a child process running exactly that (`/usr/bin/time -v`,
   "Maximum resident set size", which includes the Python + JAX runtime; the runtime alone is
   reported as its own row). Baseline in the same process: SciPy cKDTree queries both ways
   (float64), the same value.
2. knn_points at a few N (k = 16): the tiled device search and the cKDTree callback against
   the host `jaxsimp.knn`; identical neighbour lists are checked.
3. point_face_distance on a small mesh (an icosphere of 1,280 triangles, 5,000 points): all
   triangles vs 8 candidates from `mesh_candidates`, against the host `point_to_mesh_distance`.

Times in ms, best of --repeat after a warm-up, on the shared 2-core CPU (other jobs were
running: treat ratios, not absolute values, as the result).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import re
import subprocess
import sys
import time
from functools import partial

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def best_of(fn, repeat: int) -> tuple[float, float, object]:
    """(first call s, best steady s, result): fn's result is block_until_ready'd."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    steady = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        steady.append(time.perf_counter() - t0)
    return first, min(steady), out


def clouds(n: int):
    rng = np.random.default_rng(0)
    return rng.random((n, 3)).astype(np.float32), rng.random((n, 3)).astype(np.float32)


def child(mode: str, n: int) -> None:
    """One measured run for the peak-memory rows (the parent reads /usr/bin/time -v)."""
    import jax

    import jaxsimp

    x, y = clouds(n)
    if mode == "runtime":  # JAX imported and one tiny jitted call: the floor of every row
        jax.block_until_ready(jax.jit(lambda a: a * 2)(x[:10]))
    elif mode.startswith("chamfer_grad_"):
        loss = partial(jaxsimp.chamfer_distance, method=mode.rsplit("_", 1)[1])
        jax.block_until_ready(jax.grad(loss, argnums=(0, 1))(x, y))
    elif mode.startswith("chamfer_"):
        jax.block_until_ready(jaxsimp.chamfer_distance(x, y, method=mode.rsplit("_", 1)[1]))
    elif mode == "ckdtree":
        from scipy.spatial import cKDTree

        cKDTree(y).query(x, k=1)
        cKDTree(x).query(y, k=1)


def peak_mb(mode: str, n: int) -> float:
    out = subprocess.run(
        ["/usr/bin/time", "-v", sys.executable, __file__, "--child", mode, "--chamfer-n", str(n)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "codec")])},
    )
    kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", out.stderr).group(1))
    return kb / 1024


def chamfer_table(n: int, repeat: int, methods: list[str]) -> list[str]:
    import jax
    from scipy.spatial import cKDTree

    import jaxsimp

    x, y = clouds(n)

    def host():
        dx, _ = cKDTree(y.astype(np.float64)).query(x.astype(np.float64), k=1)
        dy, _ = cKDTree(x.astype(np.float64)).query(y.astype(np.float64), k=1)
        return np.mean(dx**2) + np.mean(dy**2)

    _, hsteady, hvalue = best_of(host, repeat)
    rows = [
        f"### chamfer_distance, two {n:,}-point float32 clouds (tile 1024)",
        "| method | compile ms | steady ms | vs cKDTree | peak RSS MB (child) | value |",
        "|---|---|---|---|---|---|",
        f"| JAX runtime alone (import + one tiny jit) | | | | {peak_mb('runtime', n):.0f} | |",
    ]
    for method in methods:
        loss = partial(jaxsimp.chamfer_distance, method=method)
        grad = jax.jit(jax.value_and_grad(loss, argnums=(0, 1)))
        first, steady, value = best_of(lambda: loss(x, y), repeat)
        gfirst, gsteady, (gvalue, _) = best_of(lambda: grad(x, y), repeat)
        rows += [
            f"| {method}: loss | {1e3 * (first - steady):.0f} | {1e3 * steady:.0f} | "
            f"{steady / hsteady:.1f}x | {peak_mb('chamfer_' + method, n):.0f} | "
            f"{float(value):.9f} |",
            f"| {method}: loss + grad of both clouds | {1e3 * (gfirst - gsteady):.0f} | "
            f"{1e3 * gsteady:.0f} | {gsteady / hsteady:.1f}x | "
            f"{peak_mb('chamfer_grad_' + method, n):.0f} | {float(gvalue):.9f} |",
        ]
        rows.append(
            f"relative difference ({method} vs cKDTree): {abs(float(value) - hvalue) / hvalue:.1e}"
        )
    rows.insert(
        4,
        f"| SciPy cKDTree both ways (float64, baseline) | | {1e3 * hsteady:.0f} | 1.0x | "
        f"{peak_mb('ckdtree', n):.0f} | {hvalue:.9f} |",
    )
    return rows


def knn_table(sizes: list[int], repeat: int, k: int = 16) -> list[str]:
    import jaxsimp

    rows = [
        f"### knn_points (k = {k}, float32, tile 1024) vs host jaxsimp.knn (cKDTree)",
        "| N | method | compile ms | steady ms | vs host | same neighbours |",
        "|---|---|---|---|---|---|",
    ]
    rng = np.random.default_rng(1)
    for n in sizes:
        x = rng.random((n, 3)).astype(np.float32)
        _, hsteady, (hidx, _) = best_of(lambda: jaxsimp.knn(x, k=k, distances=False), repeat)
        for method in ("tiled", "kdtree"):
            first, steady, (idx, _) = best_of(
                lambda: jaxsimp.knn_points(x, k=k, method=method), repeat
            )
            same = np.mean(np.asarray(idx) == hidx)
            rows.append(
                f"| {n:,} | {method} | {1e3 * (first - steady):.0f} | {1e3 * steady:.1f} | "
                f"{steady / hsteady:.1f}x | {100 * same:.2f} % |"
            )
        rows.append(f"| {n:,} | host jaxsimp.knn | | {1e3 * hsteady:.1f} | 1.0x | |")
    return rows


def mesh_table(repeat: int) -> list[str]:
    import trimesh

    import jaxsimp

    sphere = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(sphere.vertices, np.float32)
    f = np.asarray(sphere.faces, np.int32)
    p = (np.random.default_rng(2).normal(size=(5000, 3)) * 0.6).astype(np.float32)
    _, hsteady, want = best_of(lambda: jaxsimp.point_to_mesh_distance(p, v, f) ** 2, repeat)
    pc, _ = jaxsimp.mesh_candidates(p, v, f, k=8)
    rows = [
        f"### point_face_distance: {len(p):,} points, icosphere of {len(f):,} triangles (float32)",
        "| method | compile ms | steady ms | vs host | max abs diff of d² vs host |",
        "|---|---|---|---|---|",
    ]
    for name, fn in (
        ("all triangles (tiled)", lambda: jaxsimp.point_face_distance(p, v, f)),
        (
            "8 candidates (mesh_candidates)",
            lambda: jaxsimp.point_face_distance(p, v, f, candidates=pc),
        ),
    ):
        first, steady, got = best_of(fn, repeat)
        err = np.max(np.abs(np.asarray(got, np.float64) - want))
        rows.append(
            f"| {name} | {1e3 * (first - steady):.0f} | {1e3 * steady:.1f} | "
            f"{steady / hsteady:.2f}x | {err:.1e} |"
        )
    rows.append(f"| host point_to_mesh_distance (float64) | | {1e3 * hsteady:.1f} | 1.0x | |")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chamfer-n", type=int, default=100_000)
    ap.add_argument("--chamfer-methods", default="tiled,kdtree")
    ap.add_argument("--knn-n", default="2000,10000,30000")
    ap.add_argument("--only", help="one table: chamfer, knn or mesh")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--save", action="store_true")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.chamfer_n)
        return
    head = (
        f"$ OPENBLAS_NUM_THREADS=1 python benchmarks/losses.py   # {time.strftime('%Y-%m-%d')}, "
        f"{os.cpu_count()}-core CPU, load {os.getloadavg()[0]:.1f}"
    )
    out = [head, ""]
    tables = {
        "chamfer": lambda: chamfer_table(
            args.chamfer_n, args.repeat, args.chamfer_methods.split(",")
        ),
        "knn": lambda: knn_table([int(s) for s in args.knn_n.split(",")], args.repeat),
        "mesh": lambda: mesh_table(args.repeat),
    }
    for name, table in tables.items():
        if args.only and name != args.only:
            continue
        rows = table()
        print("\n".join(rows), flush=True)
        out += rows + [""]
    if args.save:
        (ROOT / "benchmarks" / "results" / "losses.txt").write_text("\n".join(out))


if __name__ == "__main__":
    main()
