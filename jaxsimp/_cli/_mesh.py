"""`jaxsimp reconstruct` and `jaxsimp lod`: simplify a point cloud, reconstruct a mesh from the
kept points and write levels of detail. Uses only the public jaxsimp API.

    jaxsimp reconstruct IN -o OUT [--levels N | --counts a,b,c] [--order feature|uniform]
    jaxsimp lod IN -o OUT.usd [--levels N | --counts a,b,c] [--order feature|uniform]

OUT .ply/.obj/.glb holds one level; with several levels they go to OUT_lod0.ply, OUT_lod1.ply,
… unless OUT ends in .usd/.usda/.usdc (one file, variant set `lod`).

The defaults are the best measured pipeline (benchmarks/results/recon.txt): DSO pair
contraction to 10 % of the points, then the plane-quadric vertex fit and edge flips, whose RMS
error is the lowest of our pipelines on the bunny and the Armadillo at 10 % and 3 %.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

from ._core import add_command, check_output, status, steps, write_report

USD_SUFFIXES = (".usd", ".usda", ".usdc")
# jaxsimp.internal.MESH_SUFFIXES (a test checks they agree), here so that checking -o before
# the work does not load JAX first.
MESH_SUFFIXES = (".ply", ".obj", ".glb")
_DEFAULT_RATIO = 0.1  # finest level when no amount is given to the (default) dso method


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


def _add_options(p: argparse.ArgumentParser, *, default_levels: int | None) -> None:
    p.add_argument(
        "input",
        metavar="IN",
        help="input .ply, .obj, .xyz or .npz points (faces, if any, are the reference for the "
        "error report)",
    )
    amount = p.add_mutually_exclusive_group()
    amount.add_argument(
        "--flatness",
        type=float,
        metavar="F",
        help="octree flatness f in [0, 1/3], e.g. 0.005 (the octree's default amount)",
    )
    amount.add_argument(
        "--target", type=int, metavar="N", help="points in the finest level, 1..N_in"
    )
    amount.add_argument(
        "--ratio",
        type=float,
        metavar="R",
        help="finest level as a fraction of the input points, in (0, 1], e.g. 0.03 "
        f"(default {_DEFAULT_RATIO} with --method dso)",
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
        choices=("feature", "uniform"),
        default="feature",
        help="feature: one-ring coplanar reduction (keeps features); uniform: depth-first "
        "octree reduction (needs --method octree)",
    )
    p.add_argument(
        "--method",
        choices=("dso", "octree"),
        default="dso",
        help="finest level by DSO pair contraction (thesis 4.2) or octree coplanarity (4.1)",
    )
    p.add_argument(
        "--fit",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="move the vertices to their plane-quadric optimum over the input points "
        "(jaxsimp.fit_vertices), then flip edges towards them (jaxsimp.flip_edges): lower "
        "error, but the vertices are no longer input points",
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
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress and no summary; the Metro error (seconds per level) is then computed "
        "only for --report or a USD output",
    )


def add_mesh_commands(commands) -> None:
    """Register `reconstruct` and `lod` on the `jaxsimp` command table."""
    p = add_command(
        commands,
        "reconstruct",
        help="simplify points and reconstruct a triangle mesh (optionally levels of detail)",
        description="Simplify a point cloud, triangulate the kept points (they become the "
        "vertices) and write the mesh.",
    )
    _add_options(p, default_levels=None)
    p.add_argument(
        "-o", "--output", metavar="OUT", required=True, help="output .ply, .obj, .glb or .usd"
    )
    p.set_defaults(run=_run)
    p = add_command(
        commands,
        "lod",
        help="write levels of detail as one USD file (variant set 'lod')",
        description="Like reconstruct, with the levels written as variants of one USD mesh.",
    )
    _add_options(p, default_levels=4)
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


def _output_paths(args: argparse.Namespace) -> list[pathlib.Path]:
    """OUT, and OUT_lod0 … for each level asked for: every file -o may write."""
    out = pathlib.Path(args.output)
    if out.suffix.lower() in USD_SUFFIXES:
        return [out]
    n = len(args.counts) + 1 if args.counts else max(1, args.levels or 1)
    return [out] + (_level_paths(args.output, n) if n > 1 else [])


def _run(args: argparse.Namespace) -> int:
    import jaxsimp

    outputs = _output_paths(args)
    for path in outputs:
        check_output(path, inputs=[args.input], suffixes=MESH_SUFFIXES + USD_SUFFIXES)
    check_output(args.report, inputs=[args.input], outputs=outputs, what="--report")
    if args.samples < 1:
        raise ValueError(f"--samples must be >= 1, got {args.samples}")
    ratio = args.ratio
    if args.method == "dso" and args.target is None and ratio is None:
        if args.flatness is not None:
            raise ValueError("--flatness applies to --method octree")
        ratio = _DEFAULT_RATIO
    start = time.perf_counter()
    data = jaxsimp.read_points(args.input)
    seconds = {"read": time.perf_counter() - start}
    with status("simplifying", quiet=args.quiet) as update:
        result = jaxsimp.reconstruct_lod(
            data.points,
            flatness=args.flatness,
            target=args.target,
            ratio=ratio,
            counts=args.counts,
            levels=args.levels,
            order=args.order,
            method=args.method,
            k=args.k,
            fit=args.fit,
            progress=update,
        )
    seconds["simplify"] = time.perf_counter() - start - seconds["read"]
    # The Metro error costs more than the simplification on small clouds: only when the
    # summary shows it, the report or a USD file (jaxsimp:error) stores it.
    to_usd = pathlib.Path(args.output).suffix.lower() in USD_SUFFIXES
    want_error = data.faces is not None and (not args.quiet or bool(args.report) or to_usd)
    mark = time.perf_counter()
    rows = _level_rows(result, data, samples=args.samples if want_error else None, quiet=args.quiet)
    seconds["error"] = time.perf_counter() - mark
    mark = time.perf_counter()
    written = _write_levels(args.output, result.meshes, rows)
    seconds["write"] = time.perf_counter() - mark
    seconds["total"] = time.perf_counter() - start
    if not args.quiet:
        _print_summary(args.input, result, rows, seconds, written)
    write_report(
        args.report,
        {
            "input": str(args.input),
            "output": written,
            "method": args.method,
            "order": args.order,
            "fit": args.fit,
            "seconds": seconds,
            "flatness": result.simplified.flatness,
            "levels": rows,
        },
    )
    return 0


def _level_rows(result, data, *, samples: int | None, quiet: bool) -> list[dict]:
    """Per level: points, faces, topology and, with `samples`, the Metro error against the
    input's faces (a bar of one step per level: 100k samples take seconds per level)."""
    import jaxsimp

    rows = []
    for mesh, idx in zip(result.meshes, result.indices):
        topo = jaxsimp.topology_report(mesh.faces, len(mesh.vertices))
        rows.append({"points": int(len(idx)), "faces": int(len(mesh.faces)), **topo._asdict()})
    if samples is None:
        return rows
    with steps(len(rows), quiet=quiet) as advance:
        for i, (row, mesh) in enumerate(zip(rows, result.meshes)):
            advance(f"Metro error lod{i}")
            row["error"] = jaxsimp.mesh_error(
                mesh.vertices, mesh.faces, data.points, data.faces, samples=samples
            )
    return rows


def _write_levels(output: str, meshes, rows: list[dict]) -> list[str]:
    import jaxsimp

    if pathlib.Path(output).suffix.lower() in USD_SUFFIXES:
        errors = [r["error"]["rms"] for r in rows] if rows and "error" in rows[0] else None
        jaxsimp.write_lod_usd(output, meshes, errors=errors)
        return [output]
    written = [str(p) for p in _level_paths(output, len(meshes))]
    for path, mesh in zip(written, meshes):
        jaxsimp.write_mesh(path, mesh)
    return written


def _print_summary(source: str, result, rows: list[dict], seconds: dict, written) -> None:
    parts = [f"simplify {seconds['simplify']:.2f} s"]
    if rows and "error" in rows[0]:
        parts.append(f"Metro error {seconds['error']:.2f} s")
    timing = f"in {seconds['total']:.2f} s ({', '.join(parts)})"
    levels = f"{len(rows)} level(s) {timing} → {', '.join(written)}"
    print(f"{source}: {result.simplified.input_count} points → {levels}", file=sys.stderr)
    for i, row in enumerate(rows):
        err = row.get("error")
        figures = (
            f"  RMS {err['rms']:.2e}  Hausdorff {err['hausdorff']:.2e} (of the diagonal)"
            if err
            else ""
        )
        print(
            f"  lod{i}: {row['points']} points ({row['unreferenced_vertices']} in no face), "
            f"{row['faces']} faces, {row['components']} piece(s), "
            f"χ {row['euler_characteristic']}, {row['boundary_loops']} boundary loops, "
            f"{row['non_manifold_edges']} non-manifold edges{figures}",
            file=sys.stderr,
        )
