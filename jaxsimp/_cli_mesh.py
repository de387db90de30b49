"""`jaxsimp reconstruct` and `jaxsimp lod`: simplify a point cloud, reconstruct a mesh from the
kept points and write levels of detail. Registered by `jaxsimp._cli.build_parser`; uses only
the public jaxsimp API. Exit codes as in jaxsimp._cli (0 ok, 1 data/file error, 2 usage).

    jaxsimp reconstruct IN -o OUT [--levels N | --counts a,b,c] [--order uniform|feature]
    jaxsimp lod IN -o OUT.usd [--levels N | --counts a,b,c] [--order uniform|feature]

OUT .ply/.obj/.glb holds one level; with several levels they go to OUT_lod0.ply, OUT_lod1.ply,
… unless OUT ends in .usd/.usda/.usdc (one file, variant set `lod`).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

USD_SUFFIXES = (".usd", ".usda", ".usdc")


def _counts(text: str) -> list[int]:
    try:
        values = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}"
        ) from None
    if not values or any(v < 4 for v in values):
        raise argparse.ArgumentTypeError(f"each count must be >= 4, got {text!r}")
    return values


def _add_common(p: argparse.ArgumentParser, *, default_levels: int | None) -> None:
    p.add_argument(
        "input",
        metavar="IN",
        help="input .ply, .obj, .xyz or .npz points (faces, if any, are the reference for the error report)",
    )
    amount = p.add_mutually_exclusive_group()
    amount.add_argument(
        "--flatness",
        type=float,
        metavar="F",
        help="octree flatness f in [0, 1/3], e.g. 0.005 (default when nothing else is given)",
    )
    amount.add_argument(
        "--target", type=int, metavar="N", help="points in the finest level, 1..N_in"
    )
    amount.add_argument(
        "--ratio",
        type=float,
        metavar="R",
        help="finest level as a fraction of the input points, in (0, 1], e.g. 0.1",
    )
    levels = p.add_mutually_exclusive_group()
    levels.add_argument(
        "--levels",
        type=int,
        metavar="N",
        default=default_levels,
        help="levels of detail, each half the points of the one before, >= 1",
    )
    levels.add_argument(
        "--counts",
        type=_counts,
        metavar="a,b,c",
        help="point counts of the coarser levels, each >= 4, e.g. 2000,500",
    )
    p.add_argument(
        "--order",
        choices=("uniform", "feature"),
        default="uniform",
        help="uniform: depth-first octree reduction; feature: one-ring coplanar reduction (keeps features)",
    )
    p.add_argument(
        "--method",
        choices=("octree", "dso"),
        default="octree",
        help="finest level by octree coplanarity (4.1) or DSO pair contraction (4.2; needs --target/--ratio, feature order for levels)",
    )
    p.add_argument(
        "--fit",
        action="store_true",
        help="move the vertices to their plane-quadric optimum over the input points (jaxsimp.fit_vertices), then flip edges towards them (jaxsimp.flip_edges): lower error, vertices no longer input points",
    )
    p.add_argument(
        "-k", type=int, default=16, help="neighbours for normals and reconstruction, 8..64"
    )
    p.add_argument(
        "--samples",
        type=int,
        default=100_000,
        help="Metro samples per surface for the error report, >= 1",
    )
    p.add_argument(
        "--report",
        metavar="JSON",
        help="write a JSON report (per level: points, faces, topology, Metro error)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--debug", action="store_true", help="show the full traceback of an error")


def add_mesh_commands(sub: argparse._SubParsersAction) -> None:
    """Register `reconstruct` and `lod` on the `jaxsimp` subparsers."""
    from ._cli import _Help  # _cli imports this module: take its formatter at call time

    p = sub.add_parser(
        "reconstruct",
        help="simplify points and reconstruct a triangle mesh (optionally levels of detail)",
        description="Octree-simplify a point cloud, triangulate the kept points (they become the vertices) and write the mesh.",
        formatter_class=_Help,
    )
    _add_common(p, default_levels=None)
    p.add_argument(
        "-o", "--output", metavar="OUT", required=True, help="output .ply, .obj, .glb or .usd"
    )
    p.set_defaults(run=_run)
    p = sub.add_parser(
        "lod",
        help="write levels of detail as one USD file (variant set 'lod')",
        description="Like reconstruct, with the levels written as variants of one USD mesh.",
        formatter_class=_Help,
    )
    _add_common(p, default_levels=4)
    p.add_argument(
        "-o", "--output", metavar="OUT.usd", required=True, help="output .usd, .usda or .usdc"
    )
    p.set_defaults(run=_run_lod)


def _run_lod(args: argparse.Namespace) -> int:
    if pathlib.Path(args.output).suffix.lower() not in USD_SUFFIXES:
        raise ValueError(f"-o must end in one of {USD_SUFFIXES}, got {args.output!r}")
    return _run(args)


def _level_paths(output: str, n: int) -> list[pathlib.Path]:
    out = pathlib.Path(output)
    if n == 1:
        return [out]
    return [out.with_name(f"{out.stem}_lod{i}{out.suffix}") for i in range(n)]


def _run(args: argparse.Namespace) -> int:
    from rich.console import Console

    import jaxsimp

    suffix = pathlib.Path(args.output).suffix.lower()
    if suffix not in jaxsimp.MESH_SUFFIXES + USD_SUFFIXES:
        raise ValueError(
            f"-o must end in one of {jaxsimp.MESH_SUFFIXES + USD_SUFFIXES}, got {args.output!r}"
        )
    if args.samples < 1:
        raise ValueError(f"--samples must be >= 1, got {args.samples}")
    data = jaxsimp.read_points(args.input)
    console = Console(stderr=True, quiet=args.quiet)
    start = time.perf_counter()
    with console.status("simplifying") as status:
        result = jaxsimp.reconstruct_lod(
            data.points,
            flatness=args.flatness,
            target=args.target,
            ratio=args.ratio,
            counts=args.counts,
            levels=args.levels,
            order=args.order,
            method=args.method,
            k=args.k,
            fit=args.fit,
            progress=lambda stage: status.update(stage),
        )
    seconds = time.perf_counter() - start
    rows = []
    for mesh, idx in zip(result.meshes, result.indices):
        topo = jaxsimp.topology_report(mesh.faces, len(mesh.vertices))
        row = {"points": int(len(idx)), "faces": int(len(mesh.faces)), **topo._asdict()}
        if data.faces is not None:
            row["error"] = jaxsimp.mesh_error(
                mesh.vertices, mesh.faces, data.points, data.faces, samples=args.samples
            )
        rows.append(row)
    errors = [r["error"]["rms"] for r in rows] if data.faces is not None else None
    if suffix in USD_SUFFIXES:
        jaxsimp.write_lod_usd(args.output, result.meshes, errors=errors)
        written = [args.output]
    else:
        written = [str(p) for p in _level_paths(args.output, len(result.meshes))]
        for path, mesh in zip(written, result.meshes):
            jaxsimp.write_mesh(path, mesh)
    console.print(
        f"{args.input}: {result.simplified.input_count} points → {len(rows)} level(s) in {seconds:.2f} s → {', '.join(written)}"
    )
    for i, row in enumerate(rows):
        err = row.get("error")
        figures = (
            f"  RMS {err['rms']:.2e}  Hausdorff {err['hausdorff']:.2e} (of the diagonal)"
            if err
            else ""
        )
        console.print(
            f"  lod{i}: {row['points']} points, {row['faces']} faces, {row['boundary_loops']} boundary loops, "
            f"{row['non_manifold_edges']} non-manifold edges{figures}"
        )
    if args.report:
        report = {
            "input": str(args.input),
            "output": written,
            "order": args.order,
            "fit": args.fit,
            "seconds": seconds,
            "flatness": result.simplified.flatness,
            "levels": rows,
        }
        with open(args.report, "w") as fh:
            json.dump(report, fh, indent=2)
    return 0
