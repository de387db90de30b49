"""The `jaxsimp` command line: `jaxsimp simplify IN -o OUT ...` (more subcommands plug into
`build_parser` as further subparsers). Uses only the public jaxsimp API.

Exit codes: 0 success; 1 a library or file error (one line on stderr, `--debug` for the
traceback); 2 a usage error (argparse's own, or an option value the library refuses).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence

from ._cli_mesh import add_mesh_commands

# One OpenBLAS thread: two ran 20-40x slower on small shared machines (DESIGN.md §5).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be ≥ 1, got {value}")
    return value


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a default only where there is one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        if action.default in (None, False, argparse.SUPPRESS):
            return action.help or ""
        return super()._get_help_string(action)


def _common() -> argparse.ArgumentParser:
    """Options every subcommand takes (subcommands added later should use it as a parent)."""
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    return p


def _add_simplify(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simplify",
        parents=[_common()],
        help="simplify a point cloud (octree coplanarity or DSO pair contraction)",
        description="Simplify a point cloud; the output points are input points, written with their normals.",
        formatter_class=_Help,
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
        help="drop outliers: points whose k-th neighbour is over F x the median k-th-neighbour distance away, F > 1; 0 keeps every point",
    )
    p.add_argument(
        "--report",
        metavar="JSON",
        help="write a JSON report (counts, time, options; errors vs the input mesh when IN has faces)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(run=_run_simplify)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="jaxsimp", description="Differentiable JAX simplification of 3D data."
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_simplify(sub)
    add_mesh_commands(sub)
    return parser


def _run_simplify(args: argparse.Namespace) -> int:
    from rich.console import Console

    import jaxsimp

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
    console = Console(stderr=True, quiet=args.quiet)
    start = time.perf_counter()
    with console.status("simplifying") as status:
        result = jaxsimp.simplify(
            data.points,
            method=args.method,
            flatness=args.flatness,
            target=args.target,
            ratio=args.ratio,
            max_cost=args.max_cost,
            k=args.k,
            isolation=args.isolation or None,
            progress=lambda stage: status.update(stage),
        )
    seconds = time.perf_counter() - start
    jaxsimp.write_points(args.output, result.points, normals=result.normals)
    dropped = f", {result.isolated.size} outliers dropped" if result.isolated.size else ""
    console.print(
        f"{args.input}: {result.input_count} → {result.indices.size} points ({args.method}{dropped}) in {seconds:.2f} s → {args.output}"
    )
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
        with open(args.report, "w") as fh:
            json.dump(report, fh, indent=2)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    import jaxsimp

    try:
        return args.run(args)
    except (ValueError, TypeError) as exc:
        if args.debug:
            raise
        parser.exit(2, f"jaxsimp {args.command}: error: {exc}\n")
    except (jaxsimp.JaxsimpError, OSError) as exc:
        if args.debug:
            raise
        print(f"jaxsimp {args.command}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
