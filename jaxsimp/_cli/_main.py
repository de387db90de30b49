"""`jaxsimp simplify` and the `jaxsimp` parser; `reconstruct` and `lod` come from `_mesh`,
`demo` from `_demo`.

Uses only the public jaxsimp API; exit codes and errors as in `_core` (0 ok, 1 data or file
error, 2 usage).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

from ._core import add_command, build_parser, check_output, cli_main, status, write_report
from ._mesh import add_mesh_commands


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1, got {value}")
    return value


def _add_simplify(commands) -> None:
    p = add_command(
        commands,
        "simplify",
        help="simplify a point cloud (octree coplanarity or DSO pair contraction)",
        description="Simplify a point cloud; the output points are input points, written with "
        "their normals. The default, the octree, keeps the lowest Hausdorff error of the two "
        "methods on the shared scans; dso is the better start for a mesh (jaxsimp reconstruct).",
    )
    p.add_argument(
        "input",
        metavar="IN",
        help="input .ply, .obj, .xyz or .npz (points; faces are used for --report)",
    )
    p.add_argument(
        "-o", "--output", metavar="OUT", required=True, help="output .ply, .obj, .xyz or .npz"
    )
    p.add_argument(
        "--method",
        choices=("octree", "dso"),
        default="octree",
        help="octree: coplanarity octree (thesis 4.1); dso: feature-aware pair contraction (4.2)",
    )
    amount = p.add_mutually_exclusive_group()
    amount.add_argument(
        "--flatness",
        type=float,
        metavar="F",
        help="octree flatness f in [0, 1/3], e.g. 0.005 (the default when nothing else is given)",
    )
    amount.add_argument("--target", type=_positive_int, metavar="N", help="points to keep, 1..N_in")
    amount.add_argument(
        "--ratio", type=float, metavar="R", help="fraction of points to keep, in (0, 1], e.g. 0.1"
    )
    p.add_argument(
        "--max-cost",
        type=float,
        metavar="C",
        help="dso: stop when no pair costs ≤ C (fraction of the squared bbox diagonal, e.g. 1e-6)",
    )
    p.add_argument("-k", type=int, default=16, help="neighbours for normals and DSO, 3..N_in-1")
    p.add_argument(
        "--isolation",
        type=float,
        default=10.0,
        metavar="F",
        help="drop outliers: points whose k-th neighbour is over F x the median k-th-neighbour "
        "distance away, F > 1; 0 keeps every point",
    )
    p.add_argument(
        "--report",
        metavar="JSON",
        help="write a JSON report (counts, time, options; errors against the input mesh when "
        "IN has faces)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(run=_run_simplify)


def _add_demo(commands) -> None:
    from ._demo import MIN_POINTS, run

    p = add_command(
        commands,
        "demo",
        help="simplify and reconstruct a built-in procedural point cloud (no downloads)",
        description="Sample a torus, keep 10 % of its points (octree, dso), triangulate them as "
        "'jaxsimp reconstruct' does and print each mesh's size, Metro error against the analytic "
        "surface and time.",
    )
    p.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="also write the input (torus.npz), the reference and the meshes (.ply) here",
    )
    p.add_argument(
        "--points",
        type=_positive_int,
        default=20_000,
        metavar="N",
        help=f"points sampled on the torus, >= {MIN_POINTS}",
    )
    p.set_defaults(run=run)


def parser() -> argparse.ArgumentParser:
    """The `jaxsimp` parser: simplify, reconstruct, lod, demo."""
    top, commands = build_parser("jaxsimp", "Differentiable JAX simplification of 3D data.")
    _add_simplify(commands)
    add_mesh_commands(commands)
    _add_demo(commands)
    return top


POINT_SUFFIXES = (".ply", ".obj", ".xyz", ".npz")  # what jaxsimp.write_points writes


def _run_simplify(args: argparse.Namespace) -> int:
    import jaxsimp

    check_output(args.output, inputs=[args.input], suffixes=POINT_SUFFIXES)
    check_output(args.report, inputs=[args.input], outputs=[args.output], what="--report")
    if args.method == "dso" and args.flatness is not None:
        raise ValueError("--flatness applies to --method octree")
    if (
        args.method == "dso"
        and args.target is None
        and args.ratio is None
        and args.max_cost is None
    ):
        raise ValueError("--method dso needs --target, --ratio or --max-cost")
    if args.isolation != 0 and not args.isolation > 1:
        raise ValueError(
            f"--isolation must be > 1, or 0 to keep every point; got {args.isolation:g}"
        )
    data = jaxsimp.read_points(args.input)
    start = time.perf_counter()
    with status("simplifying", quiet=args.quiet) as update:
        result = jaxsimp.simplify(
            data.points,
            method=args.method,
            flatness=args.flatness,
            target=args.target,
            ratio=args.ratio,
            max_cost=args.max_cost,
            k=args.k,
            isolation=args.isolation or None,
            progress=update,
        )
    seconds = time.perf_counter() - start
    jaxsimp.write_points(args.output, result.points, normals=result.normals)
    dropped = f", {result.isolated.size} outliers dropped" if result.isolated.size else ""
    summary = f"{result.input_count} → {result.indices.size} points ({args.method}{dropped})"
    if not args.quiet:
        print(f"{args.input}: {summary} in {seconds:.2f} s → {args.output}", file=sys.stderr)
    if args.report:
        report = {
            "input": str(args.input),
            "output": str(args.output),
            "method": args.method,
            "input_points": result.input_count,
            "output_points": int(result.indices.size),
            "dummy_points": int(result.dummy.sum()),
            "isolated_points": int(result.isolated.size),
            "flatness": result.flatness,
            "max_cost": result.max_cost,
            "k": args.k,
            "seconds": seconds,
        }
        if data.faces is not None:
            report["error"] = jaxsimp.point_set_error(result.points, data.points, data.faces)
        write_report(args.report, report)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run `jaxsimp ARGS`; returns the exit code (0 ok, 1 data or file error, 2 usage)."""
    return cli_main(parser(), argv)
