"""The octree's per-cell coplanarity PCA: NumPy `reduceat` against the jitted JAX kernel.

    OPENBLAS_NUM_THREADS=1 python benchmarks/octree.py [--inputs bunny,armadillo_50k,...]
        [--repeat 5] [--synthetic 200000]

Both backends of `jaxsimp.internal.octree_simplify` / `octree_for_target` run in this process
on the same points and oriented normals (from `jaxsimp.estimate_normals`, not timed), in the
two ways `simplify` calls them: a target count (N/10, the flatness bisected on one
subdivision) and a fixed flatness (0.005). Runs alternate NumPy / JAX; "steady" is the best
of --repeat runs (wall and process CPU time: the machine is shared, CPU time is the steadier
figure), "compile" is the first JAX call minus its steady time (a compile per padded level
size). "same" checks that both keep the same points (indices, dummy flags, flatness) and
give each visited cell the same relevant point. Clouds: ../shared/data/points (skipped when
absent) and a synthetic `procedural_points` cloud.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
import jaxsimp  # noqa: E402
from jaxsimp import internal  # noqa: E402
from jaxsimp._points._octree import octree_for_target  # noqa: E402

DATA = pathlib.Path(
    os.environ.get(
        "JAXSIMP_DATA", pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
    )
)
if not DATA.is_dir():
    DATA = pathlib.Path("/work/shared/data")


def clouds(names: list[str], synthetic: int):
    for name in names:
        path = DATA / "points" / f"{name}.npz"
        if path.is_file():
            yield name, np.load(path)["points"]
        else:
            print(f"{name}: {path} absent, skipped")
    if synthetic:
        yield f"torus {synthetic}", jaxsimp.procedural_points(n=synthetic, seed=0).points


def run(x, normals, mode: str, backend: str):
    if mode == "target":
        f, _, res = octree_for_target(
            x,
            normals,
            target=x.shape[0] // 10,
            base_share=0.9,
            max_depth=12,
            min_depth=None,
            near_surface=True,
            dummies=True,
            backend=backend,
        )
        return f, res
    return 0.005, internal.octree_simplify(x, normals, flatness=0.005, backend=backend)


def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def same(a, b) -> bool:
    (fa, ra), (fb, rb) = a, b
    return (
        fa == fb
        and np.array_equal(ra.indices, rb.indices)
        and np.array_equal(ra.dummy, rb.dummy)
        and np.array_equal(ra.cells.key, rb.cells.key)
        and np.array_equal(ra.cells.relevant, rb.cells.relevant)
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", default="bunny,armadillo_50k,bunny_rangescans")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--synthetic", type=int, default=200_000, help="0: none")
    args = ap.parse_args()

    rows = []
    for name, x in clouds([s for s in args.inputs.split(",") if s], args.synthetic):
        x = np.asarray(x, np.float32)
        normals, _, _ = jaxsimp.estimate_normals(x, k=16)
        for mode in ("target", "flatness"):
            out = {}
            _, wall, cpu = timed(lambda: run(x, normals, mode, "jax"))
            first = (wall, cpu)
            best = {b: [np.inf, np.inf] for b in ("numpy", "jax")}
            for _ in range(args.repeat):
                for backend in ("numpy", "jax"):
                    out[backend], wall, cpu = timed(lambda: run(x, normals, mode, backend))
                    best[backend] = [min(best[backend][0], wall), min(best[backend][1], cpu)]
            rows.append(
                (
                    name,
                    x.shape[0],
                    mode,
                    out["numpy"][1].indices.size,
                    *best["numpy"],
                    *best["jax"],
                    first[0] - best["jax"][0],
                    same(out["numpy"], out["jax"]),
                )
            )
            print(f"{name} {mode}: done", file=sys.stderr)

    print(
        "| cloud | N | mode | kept | NumPy wall ms | NumPy CPU ms | JAX wall ms | JAX CPU ms "
        "| JAX/NumPy (CPU) | JAX compile s | same |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, n, mode, kept, nw, nc, jw, jc, comp, ok in rows:
        print(
            f"| {name} | {n} | {mode} | {kept} | {1e3 * nw:.0f} | {1e3 * nc:.0f} | "
            f"{1e3 * jw:.0f} | {1e3 * jc:.0f} | {jc / nc:.2f} | {comp:.1f} | {ok} |"
        )
    ratios = [r[7] / r[5] for r in rows]
    print(
        f"geometric mean JAX/NumPy CPU time: {np.exp(np.mean(np.log(ratios))):.2f}; "
        f"same kept points everywhere: {all(r[-1] for r in rows)}"
    )


if __name__ == "__main__":
    main()
