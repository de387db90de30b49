"""Simplify-then-reconstruct against reconstruct-then-decimate (thesis 3.4 / 4.1.7, issue 6).

For the bunny and the Armadillo at 10 % and 3 % of the points:
  a-octree  jaxsimp.simplify(method="octree", ratio) + reconstruct + merge_dummy_vertices
  a-dso     jaxsimp.simplify(method="dso", ratio) + reconstruct
  a-dso+fit the same + jaxsimp.fit_vertices (vertices moved to their plane-quadric optimum over
            the input points; the mesh no longer interpolates) + jaxsimp.flip_edges (edges
            flipped where the input points lie closer to the flipped pair of faces)
  a-voxel   voxel subset (input point nearest each voxel centroid; numpy) + jaxsimp normals
            + reconstruct: the reconstruction alone on a uniform subset
  b         Open3D normals + orientation, Poisson (depth 9) of all points, then QEM
            decimation (fast-simplification) to the same vertex count
  c         Open3D voxel down-sampling + normals + ball pivoting (radii 1, 2, 4 x mean spacing)
Each pipeline runs twice in this process; "first" includes JIT compilation, "steady" is the
second run. Errors: jaxsimp.mesh_error (Metro, 100k samples per surface, / bbox diagonal).
Then PNG renderings of three levels for each LOD order (bunny) into benchmarks/out/.

    OPENBLAS_NUM_THREADS=1 /usr/bin/time -v python benchmarks/recon.py [--quick]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_info  # noqa: E402

import jaxsimp  # noqa: E402

DATA = pathlib.Path(
    os.environ.get("JAXSIMP_DATA", pathlib.Path(__file__).parents[1] / ".." / "shared" / "data")
)
OUT = pathlib.Path(__file__).parent / "out"


def voxel_subset(points: np.ndarray, target: int) -> np.ndarray:
    """Indices of the input point nearest each occupied voxel's centroid, the voxel size
    bisected so that about `target` voxels are occupied."""
    lo = points.min(axis=0)
    diag = float(np.linalg.norm(points.max(axis=0) - lo))

    def pick(h: float) -> np.ndarray:
        g = np.floor((points - lo) / h).astype(np.int64)
        side = int(g.max()) + 1
        _, cell, count = np.unique(
            (g[:, 0] * side + g[:, 1]) * side + g[:, 2], return_inverse=True, return_counts=True
        )
        centroid = np.zeros((len(count), 3))
        np.add.at(centroid, cell, points)
        centroid /= count[:, None]
        order = np.lexsort((np.linalg.norm(points - centroid[cell], axis=1), cell))
        return order[np.r_[True, cell[order][1:] != cell[order][:-1]]]

    small, large = diag / 2000, diag / 4
    for _ in range(30):
        h = np.sqrt(small * large)
        small, large = (h, large) if len(pick(h)) > target else (small, h)
    return pick(large)


def ours(x, frac, method):
    s = jaxsimp.simplify(x, method=method, ratio=frac)
    mesh = jaxsimp.reconstruct(s.points, s.normals)
    mesh, _ = jaxsimp.merge_dummy_vertices(mesh, s.dummy)
    return mesh


def ours_fit(x, frac):
    s = jaxsimp.simplify(x, method="dso", ratio=frac)
    mesh = jaxsimp.reconstruct(s.points, s.normals)
    v = jaxsimp.fit_vertices(mesh.vertices, x, faces=mesh.faces, normals=s.input_normals)
    return jaxsimp.Mesh(v, jaxsimp.flip_edges(v, mesh.faces, x))


def ours_voxel(x, frac):
    normals = jaxsimp.estimate_normals(x, k=16)[0]
    idx = voxel_subset(x.astype(np.float64), int(round(frac * len(x))))
    return jaxsimp.reconstruct(x[idx], normals[idx])


def _o3d_cloud(x, k):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x.astype(np.float64)))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(k))
    pcd.orient_normals_consistent_tangent_plane(k)
    return pcd


def poisson_qem(x, frac):
    import fast_simplification
    import open3d as o3d

    mesh, _ = o3d.geometry.TriangleMesh.create_from_point_cloud_poisson(_o3d_cloud(x, 16), depth=9)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    v, f = fast_simplification.simplify(v, f, target_count=2 * int(round(frac * len(x))))
    return jaxsimp.Mesh(v.astype(np.float32), f.astype(np.int32))


def voxel_bpa(x, frac):
    import open3d as o3d

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(x.astype(np.float64)))
    target = int(round(frac * len(x)))
    diag = float(np.linalg.norm(x.max(0) - x.min(0)))
    small, large = diag / 2000, diag / 4
    for _ in range(25):
        h = np.sqrt(small * large)
        n = len(pcd.voxel_down_sample(h).points)
        small, large = (h, large) if n > target else (small, h)
    down = pcd.voxel_down_sample(large)
    down.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(16))
    down.orient_normals_consistent_tangent_plane(16)
    spacing = float(np.mean(down.compute_nearest_neighbor_distance()))
    radii = o3d.utility.DoubleVector([spacing, 2 * spacing, 4 * spacing])
    mesh = o3d.geometry.TriangleMesh.create_from_point_cloud_ball_pivoting(down, radii)
    return jaxsimp.Mesh(np.asarray(mesh.vertices, np.float32), np.asarray(mesh.triangles, np.int32))


PIPELINES = {
    "a-octree": lambda x, f: ours(x, f, "octree"),
    "a-dso": lambda x, f: ours(x, f, "dso"),
    "a-dso+fit": ours_fit,
    "a-voxel": ours_voxel,
    "b Poisson+QEM": poisson_qem,
    "c voxel+BPA": voxel_bpa,
}


def run_table(models, fractions, samples):
    header = (
        f"{'model':<14}{'frac':>5} {'pipeline':<15}{'first s':>9}{'steady s':>9}"
        f"{'verts':>7}{'faces':>7}"
        f"{'RMS':>10}{'Hausdorff':>11}{'loops':>6}{'nm-edge':>8}{'orient':>7}{'t/b':>7}{'RMS/b':>7}"
    )
    print(header)
    print("-" * len(header))
    for name in models:
        data = np.load(DATA / "points" / f"{name}.npz")
        x, ref_faces = data["points"], data["faces"]
        ref = jaxsimp.topology_report(ref_faces, len(x))
        print(
            f"{name:<14}  reference: {len(x)} points, {len(ref_faces)} faces, "
            f"{ref.boundary_loops} boundary loops, "
            f"{ref.non_manifold_edges} non-manifold edges"
        )
        for frac in fractions:
            rows = {}
            for label, fn in PIPELINES.items():
                t0 = time.perf_counter()
                fn(x, frac)
                first = time.perf_counter() - t0
                t0 = time.perf_counter()
                mesh = fn(x, frac)
                steady = time.perf_counter() - t0
                err = jaxsimp.mesh_error(mesh.vertices, mesh.faces, x, ref_faces, samples=samples)
                topo = jaxsimp.topology_report(mesh.faces, len(mesh.vertices))
                used = len(np.unique(mesh.faces))
                rows[label] = (first, steady, used, len(mesh.faces), err, topo)
            b_time, b_rms = rows["b Poisson+QEM"][1], rows["b Poisson+QEM"][4]["rms"]
            for label, (first, steady, used, n_faces, err, topo) in rows.items():
                print(
                    f"{name:<14}{frac:>5.2f} {label:<15}{first:>9.3f}{steady:>9.3f}"
                    f"{used:>7d}{n_faces:>7d}"
                    f"{err['rms']:>10.2e}{err['hausdorff']:>11.2e}{topo.boundary_loops:>6d}"
                    f"{topo.non_manifold_edges:>8d}{topo.inconsistent_edges:>7d}"
                    f"{steady / b_time:>7.3f}{err['rms'] / b_rms:>7.2f}"
                )


def render_lods(path: pathlib.Path, counts: list[int]):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    data = np.load(DATA / "points" / "bunny.npz")
    x = data["points"]
    fig = plt.figure(figsize=(4 * len(counts), 8.4))
    for row, order in enumerate(("uniform", "feature")):
        res = jaxsimp.reconstruct_lod(x, ratio=0.1, counts=counts[1:], order=order)
        for col, (mesh, idx) in enumerate(zip(res.meshes, res.indices)):
            ax = fig.add_subplot(2, len(counts), row * len(counts) + col + 1, projection="3d")
            v = mesh.vertices[:, [0, 2, 1]]  # the bunny is y-up; matplotlib is z-up
            tri = v[mesh.faces]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-30
            # Orientation flips with the axis swap: light the faces from the viewer's side.
            shade = 0.25 + 0.75 * np.clip(-n @ np.array([0.3, -0.8, 0.5]), 0, 1)
            ax.add_collection3d(
                Poly3DCollection(
                    tri, facecolors=plt.cm.gray(shade), edgecolor=(0, 0, 0, 0.15), linewidths=0.1
                )
            )
            lo, hi = v.min(0), v.max(0)
            c, r = (lo + hi) / 2, (hi - lo).max() / 2
            (
                ax.set_xlim(c[0] - r, c[0] + r),
                ax.set_ylim(c[1] - r, c[1] + r),
                ax.set_zlim(c[2] - r, c[2] + r),
            )
            ax.view_init(elev=10, azim=-80)
            ax.set_axis_off()
            err = jaxsimp.mesh_error(mesh.vertices, mesh.faces, x, data["faces"], samples=30000)
            ax.set_title(f"{order} lod{col}: {len(idx)} points\nRMS {err['rms']:.1e}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"rendering: {path}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="bunny at 10 %% only, 30k samples")
    parser.add_argument("--no-render", action="store_true")
    args = parser.parse_args()
    blas = [f"{i['internal_api']}:{i['num_threads']}" for i in threadpool_info()]
    print(
        f"BLAS threads: {', '.join(blas)}; "
        f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}"
    )
    if args.quick:
        run_table(["bunny"], [0.1], 30_000)
    else:
        run_table(["bunny", "armadillo_50k"], [0.1, 0.03], 100_000)
    if not args.no_render:
        OUT.mkdir(exist_ok=True)
        render_lods(OUT / "recon_lod_bunny.png", [3000, 1000, 300])


if __name__ == "__main__":
    main()
