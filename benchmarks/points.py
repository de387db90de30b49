"""Point-cloud simplification benchmark: jaxsimp (octree, dso) against CGAL, Open3D,
meshoptimizer and point-cloud-utils, in one process, at equal output counts.

    OPENBLAS_NUM_THREADS=1 python benchmarks/points.py                 # calibration + table
    OPENBLAS_NUM_THREADS=1 python benchmarks/points.py --scaling       # time / peak memory to 2M
    options: --inputs bunny,armadillo_50k,bunny_rangescans --fractions 0.1,0.03 --no-recon

Quality (`jaxsimp.point_set_error`, Metro-style), ×1e-3 of the reference bbox diagonal:
offset (output point → reference surface) RMS, coverage (200k reference samples → nearest
output point) RMS and max, Hausdorff = max of both maxima. "rec": every method's points go
through the same benchmark-only reconstruction (each point takes the oriented normal of its
nearest input point, from `jaxsimp.estimate_normals` on the whole input; Open3D screened
Poisson, depth 8) and `jaxsimp.mesh_error` of that mesh to the reference (two-sided RMS and
Hausdorff, 100k samples each way). "int": the same points and normals through
`jaxsimp.reconstruct`, which interpolates them (no vertex fit, no flips). Times are steady state
(median of --repeat runs after a warm-up); "compile" is the first call minus steady state.
Our times are the whole `simplify()` at the parameter found for the count (normals, MST
orientation, octree or DSO + contraction). Peers that take a size parameter (CGAL, voxel) are
bisected to the count; reported counts are what each produced.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import subprocess
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
import jaxsimp  # noqa: E402

DATA = pathlib.Path(
    os.environ.get(
        "JAXSIMP_DATA", pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
    )
)
if not DATA.is_dir():
    DATA = pathlib.Path("/work/shared/data")


def load(name: str):
    z = np.load(DATA / "points" / f"{name}.npz")
    x = z["points"].astype(np.float64)
    ref = np.load(DATA / "points" / "bunny.npz") if name == "bunny_rangescans" else z
    return x, ref["points"].astype(np.float64), ref["faces"]


def timed(fn, repeat: int):
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    steady = statistics.median(times)
    return out, steady, max(0.0, first - steady)


def bisect(make, target: int, lo: float, hi: float, *, increasing: bool, iters: int = 30):
    """Parameter in [lo, hi] whose output count is closest to target (log-space bisection)."""
    best = None
    for _ in range(iters):
        mid = float(np.sqrt(lo * hi))
        n = make(mid)
        if best is None or abs(n - target) < abs(best[1] - target):
            best = (mid, n)
        if n == target:
            break
        if (n < target) == increasing:
            lo = mid
        else:
            hi = mid
    return best[0]


# ---- peers: each returns the output points (float64 [M, 3]) ----


def cgal_points(x, method: str, param: float):
    from CGAL.CGAL_Point_set_3 import Point_set_3
    from CGAL.CGAL_Point_set_processing_3 import (
        grid_simplify_point_set,
        hierarchy_simplify_point_set,
    )

    ps = Point_set_3()
    ps.insert_range(x.ravel())
    t0 = time.perf_counter()
    if method == "hierarchy":
        hierarchy_simplify_point_set(
            ps, size=max(1, int(round(param))), maximum_variation=1.0 / 3.0
        )
    else:
        grid_simplify_point_set(ps, param)
    dt = time.perf_counter() - t0
    ps.collect_garbage()
    return np.array([[p.x(), p.y(), p.z()] for p in ps.points()]), dt


def peer_runs(x, target: int):
    import meshoptimizer
    import open3d as o3d
    import point_cloud_utils as pcu

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x))
    diag = float(np.linalg.norm(x.max(0) - x.min(0)))
    runs = {}

    size = bisect(
        lambda s: len(cgal_points(x, "hierarchy", s)[0]),
        target,
        1.0,
        2000.0,
        increasing=False,
        iters=16,
    )
    runs["CGAL hierarchy"] = lambda: cgal_points(x, "hierarchy", size)
    eps = bisect(
        lambda e: len(cgal_points(x, "grid", e)[0]),
        target,
        diag * 1e-4,
        diag * 0.5,
        increasing=False,
    )
    runs["CGAL grid"] = lambda: cgal_points(x, "grid", eps)
    vox = bisect(
        lambda v: len(pc.voxel_down_sample(v).points),
        target,
        diag * 1e-4,
        diag * 0.5,
        increasing=False,
    )
    runs["Open3D voxel"] = lambda: (np.asarray(pc.voxel_down_sample(vox).points), None)
    runs["Open3D farthest-point"] = lambda: (
        np.asarray(pc.farthest_point_down_sample(target).points),
        None,
    )
    x32 = x.astype(np.float32)

    def meshopt():
        dest = np.zeros(x.shape[0], np.uint32)
        n = meshoptimizer.simplify_points(dest, x32, target_vertex_count=target)
        return x[dest[:n]], None

    runs["meshoptimizer simplifyPoints"] = meshopt
    runs["pcu Poisson-disk"] = lambda: (
        x[
            pcu.downsample_point_cloud_poisson_disk(
                x, -1.0, target_num_samples=target, random_seed=1
            )
        ],
        None,
    )
    return runs


def our_runs(x, target: int):
    oct_target = jaxsimp.simplify(x, target=target)
    f, depth = oct_target.flatness, oct_target.min_depth
    return {
        "jaxsimp octree": lambda: (
            jaxsimp.simplify(x, flatness=f, min_depth=depth).points.astype(np.float64),
            None,
        ),
        "jaxsimp dso": lambda: (
            jaxsimp.simplify(x, method="dso", target=target).points.astype(np.float64),
            None,
        ),
    }, (f, depth)


def reconstruct(points, normals):
    """Screened Poisson (Open3D, depth 8) of `points`, each with the oriented normal of its
    nearest input point (`normals`): the same normals for every method, so that the
    reconstruction measures where the points are, not how well normals were re-estimated on
    few points."""
    import open3d as o3d

    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pc.normals = o3d.utility.Vector3dVector(normals.astype(np.float64))
    mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(pc, depth=8)
    return np.asarray(mesh.vertices), np.asarray(mesh.triangles)


def interpolate(points, normals):
    """`jaxsimp.reconstruct` of `points` (the points become the vertices), normals as in
    `reconstruct`: an interpolating surface, so the error shows where the points are; Poisson
    at depth 8 smooths that difference away (all methods within ±5 % on the bunny)."""
    mesh = jaxsimp.reconstruct(points, normals)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def table(name: str, fraction: float, repeat: int, recon: bool):
    x, rv, rf = load(name)
    target = max(1, round(fraction * x.shape[0]))
    ours, (f, depth) = our_runs(x, target)
    runs = {**ours, **peer_runs(x, target)}
    x_normals = jaxsimp.estimate_normals(x, k=16)[0] if recon else None
    x_tree = cKDTree(x) if recon else None
    print(
        f"\n### {name}: {x.shape[0]} points -> ~{target} ({fraction:.0%}); "
        f"octree flatness found f = {f:.3g}, min_depth {depth}"
    )
    print("errors x1e-3 of the reference bbox diagonal; times in ms (steady; compile apart)")
    head = (
        f"| {'method':30s} | {'count':>6s} | {'ms':>9s} | {'compile':>8s} | {'off rms':>7s} | "
        f"{'cov rms':>7s} | {'cov max':>7s} | {'Hausd.':>7s} |"
    )
    if recon:
        head += f" {'rec rms':>7s} | {'rec Hd':>7s} | {'int rms':>7s} | {'int Hd':>7s} |"
    print(head)
    print("|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|")
    rows = {}
    for method, fn in runs.items():
        (pts, inner), steady, compile_s = timed(fn, repeat)
        # CGAL's own time excludes building its Point_set_3 from NumPy.
        ms = 1e3 * (inner if inner is not None else steady)
        err = jaxsimp.point_set_error(pts, rv, rf, samples=200_000)
        row = dict(count=pts.shape[0], ms=ms, compile=1e3 * compile_s, **err)
        if recon:
            # Each point takes its nearest input point's normal, for both reconstructions.
            normals = x_normals[x_tree.query(pts)[1]]
            mv, mf = reconstruct(pts, normals)
            rec = jaxsimp.mesh_error(mv, mf, rv, rf, samples=100_000)
            row["rec_rms"], row["rec_hd"] = rec["rms"], rec["hausdorff"]
            mv, mf = interpolate(pts, normals)
            rec = jaxsimp.mesh_error(mv, mf, rv, rf, samples=100_000)
            row["int_rms"], row["int_hd"] = rec["rms"], rec["hausdorff"]
        rows[method] = row
        line = (
            f"| {method:30s} | {row['count']:6d} | {ms:9.1f} | {row['compile']:8.0f} | "
            f"{1e3 * err['offset_rms']:7.2f} | {1e3 * err['coverage_rms']:7.2f} | "
            f"{1e3 * err['coverage_max']:7.2f} | {1e3 * err['hausdorff']:7.2f} |"
        )
        if recon:
            line += (
                f" {1e3 * row['rec_rms']:7.2f} | {1e3 * row['rec_hd']:7.2f} |"
                f" {1e3 * row['int_rms']:7.2f} | {1e3 * row['int_hd']:7.2f} |"
            )
        print(line, flush=True)
    peers = {k: v for k, v in rows.items() if not k.startswith("jaxsimp")}
    keys = [("coverage_rms", "cov rms"), ("hausdorff", "Hausdorff")]
    if recon:
        keys += [
            ("rec_rms", "Poisson rms"),
            ("rec_hd", "Poisson Hausdorff"),
            ("int_rms", "interpolating rms"),
            ("int_hd", "interpolating Hausdorff"),
        ]
    for ours_name in ("jaxsimp octree", "jaxsimp dso"):
        parts = []
        for key, label in keys:
            best = min(peers, key=lambda k: peers[k][key])
            parts.append(
                f"{label} {rows[ours_name][key] / peers[best][key]:.2f}x best peer ({best})"
            )
        print(f"{ours_name}: " + "; ".join(parts))
    hier = rows["CGAL hierarchy"]["ms"]
    print(
        f"time: octree {rows['jaxsimp octree']['ms'] / hier:.2f}x, "
        f"dso {rows['jaxsimp dso']['ms'] / hier:.2f}x CGAL hierarchy"
    )


def calibration():
    x, _, faces = load("bunny")
    print("### bunny calibration (thesis fig. 4.4 on its 34,838-point bunny)")
    print(
        "| input | flatness f | thesis | leaves (relevant points) | + near-surface splits "
        "| + dummy vertices |"
    )
    print("|---|---|---|---|---|---|")
    # bun_zipper has 1,113 vertices no face uses; without them it is the 34,834-point variant.
    for label, pts in (("all 35,947", x), ("referenced 34,834", x[np.unique(faces)])):
        nrm, _, _ = jaxsimp.estimate_normals(pts, k=16)
        for f, thesis in ((0.005, 5616), (0.001, 12307)):
            plain = jaxsimp.internal.octree_simplify(
                pts, nrm, flatness=f, near_surface=False, dummies=False
            ).indices.size
            near = jaxsimp.internal.octree_simplify(
                pts, nrm, flatness=f, dummies=False
            ).indices.size
            full = jaxsimp.internal.octree_simplify(pts, nrm, flatness=f)
            print(
                f"| {label} | {f} | {thesis} | {plain} | {near} | "
                f"{full.indices.size} ({int(full.dummy.sum())} dummies) |"
            )


def scaling_child(n: int, method: str):
    x, rv, rf = load("armadillo_50k")
    pts = jaxsimp.sample_surface(rv, rf, count=n, seed=3)
    kw = dict(flatness=0.005) if method == "octree" else dict(method="dso", ratio=0.03)
    jaxsimp.simplify(
        pts[:20000],
        **({"flatness": 0.005} if method == "octree" else {"method": "dso", "ratio": 0.03}),
    )
    t0 = time.perf_counter()
    res = jaxsimp.simplify(pts, **kw)
    dt = time.perf_counter() - t0
    print(f"RESULT {res.indices.size} {dt:.3f}")


def scaling(sizes, methods):
    print(
        "### scaling: area-uniform samples of the Armadillo mesh; octree f = 0.005, dso ratio 0.03"
    )
    print("| method | N | kept | time s (after a 20k warm-up) | peak RSS MB |")
    print("|---|---|---|---|---|")
    for method in methods:
        for n in sizes:
            proc = subprocess.run(
                ["/usr/bin/time", "-v", sys.executable, __file__, "--child", str(n), method],
                capture_output=True,
                text=True,
            )
            res = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT")]
            rss = [ln for ln in proc.stderr.splitlines() if "Maximum resident set size" in ln]
            if not res:
                why = proc.stderr.strip().splitlines()[-1] if proc.stderr else proc.returncode
                print(f"| {method} | {n} | failed: {why} | | |")
                continue
            kept, secs = res[0].split()[1:]
            mb = int(rss[0].split(":")[1]) / 1024 if rss else float("nan")
            print(f"| {method} | {n} | {kept} | {float(secs):.2f} | {mb:.0f} |", flush=True)


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--inputs", default="bunny,armadillo_50k,bunny_rangescans")
    ap.add_argument("--fractions", default="0.1,0.03")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-recon", action="store_true")
    ap.add_argument("--no-calibration", action="store_true")
    ap.add_argument("--scaling", action="store_true")
    ap.add_argument("--sizes", default="100000,300000,1000000,2000000")
    ap.add_argument("--methods", default="octree,dso")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        scaling_child(int(args.child[0]), args.child[1])
        return
    from threadpoolctl import threadpool_info

    print(
        "BLAS threads:",
        sorted({i["num_threads"] for i in threadpool_info()}),
        "| load:",
        os.getloadavg(),
    )
    if args.scaling:
        scaling([int(s) for s in args.sizes.split(",")], args.methods.split(","))
        return
    if not args.no_calibration:
        calibration()
    for name in args.inputs.split(","):
        for fr in (float(f) for f in args.fractions.split(",")):
            table(name, fr, args.repeat, not args.no_recon)


if __name__ == "__main__":
    main()
