"""`jaxsimp demo`: simplify and reconstruct a built-in point cloud, and measure the meshes.

The cloud is `jaxsimp.procedural_points` (a torus sampled uniformly by area); each pipeline
keeps 10 % of the points and triangulates them as `jaxsimp reconstruct` does, and its mesh is
measured by the two-sided Metro error against the analytic surface (finely triangulated). No
downloads. Uses only the public jaxsimp API.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

RATIO = 0.1  # kept fraction of the points, as `jaxsimp reconstruct` keeps by default
SAMPLES = 20_000  # Metro samples per surface (50,000 change the figures by < 2 %)
MIN_POINTS = 1_000  # fewer leave too few kept points to triangulate a torus
# (label, simplification method, plane-quadric fit and edge flips, output file stem)
PIPELINES = (
    ("octree", "octree", False, "octree"),
    ("dso", "dso", False, "dso"),
    ("dso + fit", "dso", True, "dso_fit"),
)


def run(args: argparse.Namespace) -> int:
    """Print one row per pipeline: points, faces, Metro RMS and Hausdorff (% of the diagonal)."""
    import jaxsimp

    if args.points < MIN_POINTS:
        raise ValueError(f"--points must be >= {MIN_POINTS}, got {args.points}")
    cloud = jaxsimp.procedural_points(args.points)
    reference = jaxsimp.Mesh(cloud.vertices, cloud.faces)
    print(
        f"procedural torus (R 1, r 0.35): {len(cloud.points)} points sampled uniformly by area; "
        f"reference: the same torus as {len(cloud.faces)} triangles"
    )
    out = pathlib.Path(args.output) if args.output else None
    written = []
    if out:
        out.mkdir(parents=True, exist_ok=True)
        for name, write in (
            ("torus.npz", lambda p: jaxsimp.write_points(p, cloud.points, normals=cloud.normals)),
            ("reference.ply", lambda p: jaxsimp.write_mesh(p, reference)),
        ):
            write(out / name)
            written.append(name)
    from rich.console import Console
    from rich.table import Table

    table = Table("pipeline", "points", "faces", "RMS %", "Hausdorff %", "seconds")
    for label, method, fit, stem in PIPELINES:
        start = time.perf_counter()
        lod = jaxsimp.reconstruct_lod(cloud.points, method=method, ratio=RATIO, fit=fit)
        seconds = time.perf_counter() - start
        mesh = lod.meshes[0]
        err = jaxsimp.mesh_error(
            mesh.vertices, mesh.faces, cloud.vertices, cloud.faces, samples=SAMPLES
        )
        table.add_row(
            label,
            str(len(lod.indices[0])),
            str(len(mesh.faces)),
            f"{100 * err['rms']:.4f}",
            f"{100 * err['hausdorff']:.4f}",
            f"{seconds:.2f}",
        )
        if out:
            jaxsimp.write_mesh(out / f"{stem}.ply", mesh)
            written.append(f"{stem}.ply")
    Console().print(table)
    print(
        f"each keeps {RATIO:.0%} of the points; 'dso + fit' is jaxsimp reconstruct's default. "
        "Errors: two-sided Metro (Cignoni et al. 1998) against the analytic torus, in percent of "
        "its bounding-box diagonal. Seconds include JAX compilation on a first run."
    )
    if out:
        print(f"wrote {', '.join(written)} to {out}", file=sys.stderr)
    return 0
