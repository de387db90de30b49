"""The `apca` command line: encode | decode | info | eval | demo. Uses only the public API.

Exit codes: 0 success, 1 a library error (bad file, failed encode), 2 bad usage. NumPy, rich
and jaxsimp's math load inside the commands that need them, so `apca info F.apca` starts fast.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import glob
import json
import os
import pathlib
import sys
import time
from collections.abc import Iterator
from typing import Any

import apca
from jaxsimp.internal import (
    add_command,
    build_parser,
    check_output,
    cli_main,
    console,
    steps,
    write_report,
)

STREAM_BYTES = 2 << 30  # float32 frames above this are streamed even without --stream
CACHE_SUFFIXES = (".npz", ".pc2", ".mdd")
USD_SUFFIXES = (".usd", ".usda", ".usdc")
GLTF_SUFFIXES = (".glb", ".gltf")
DECODE_FORMATS = (
    ".npz, .pc2, .mdd, .usd, .usda, .usdc, .glb, .gltf, or a folder (OUT/) of per-frame .obj files"
)


def _console(*, stderr: bool = False):
    """A rich console: stdout for tables, stderr for progress bars (no wrapping off a terminal)."""
    return console(stderr=stderr)


def main(argv: list[str] | None = None) -> int:
    """Run `apca ARGS`; returns the exit code (0 ok, 1 data or file error, 2 usage)."""
    return cli_main(_parser(), argv)


def _parser() -> argparse.ArgumentParser:
    p, sub = build_parser(
        "apca", "Compress mesh animations into .apca files (affine track + per-axis PCA)."
    )
    e = add_command(
        sub,
        "encode",
        help="compress an animation",
        description="Compress IN (.npz, PC2, MDD, OBJ folder or glob, USD) into OUT.apca.",
    )
    e.add_argument("input", metavar="IN")
    e.add_argument("-o", "--output", required=True, metavar="OUT.apca")
    _quality_options(e)
    e.add_argument("--report", metavar="R.json", help="write a JSON report")
    e.add_argument(
        "--prim",
        metavar="PATH",
        help=(
            "USD input: the Mesh or Points prim, e.g. /Anim/Root/Mesh (default: the stage's "
            "only one)"
        ),
    )
    e.add_argument(
        "--frames",
        type=_frame_range,
        metavar="A:B",
        help="USD input: time codes [A, B), B may be empty (default: the stage's time range)",
    )
    e.add_argument(
        "--refine",
        action=argparse.BooleanOptionalAction,
        default=False,
        help=(
            "also search with the model refitted by world-space least squares, keeping the "
            "smallest file (apca.encode(refine=True); up to a few times the encode time plus a "
            "JAX compile; needs a --kg/--bpvf/--max-error target, not with --stream; "
            "default: off)"
        ),
    )
    _stream_options(e, automatic=f"{STREAM_BYTES >> 30} GiB")
    e.set_defaults(run=_encode)

    d = add_command(
        sub,
        "decode",
        help="decode to a point cache or meshes",
        description="Decode IN.apca to OUT.npz, OUT.pc2, OUT.mdd, a folder of per-frame OBJ "
        "files (OUT/), a USD asset (OUT.usd, .usda, .usdc; UsdSkel skeleton and blend shapes) or "
        "a glTF 2.0 asset (OUT.glb, .gltf; skin and morph targets).",
    )
    d.add_argument("input", metavar="IN.apca")
    d.add_argument("-o", "--output", required=True, metavar="OUT")
    d.add_argument(
        "--frames",
        type=_frame_range,
        metavar="A:B",
        help="decode only frames [A, B) (default: all)",
    )
    d.add_argument("--report", metavar="R.json", help="write a JSON report")
    d.add_argument(
        "--up-axis",
        choices=("Y", "Z"),
        default="Y",
        help="USD output: up axis of the decoded coordinates",
    )
    d.add_argument(
        "--meters-per-unit",
        type=_positive,
        default=1.0,
        metavar="M",
        help="USD output: metres per unit of the coordinates, > 0, e.g. 0.01",
    )
    d.set_defaults(run=_decode)

    i = add_command(
        sub,
        "info",
        help="header, chunks, sizes, rate; or a library's totals",
        description=(
            "Header, chunks, sizes and rate of FILE.apca; or, for an encode-many folder or "
            "manifest (or a folder of .apca files), the library's totals, ratio against raw "
            "float32 and per-clip rate and errors."
        ),
    )
    i.add_argument("input", metavar="FILE.apca|OUT/|MANIFEST")
    i.add_argument("--json", action="store_true", help="print JSON instead of a table")
    i.set_defaults(run=_info)

    v = add_command(sub, "eval", help="KG, RMS and max error against the original")
    v.add_argument("original", metavar="ORIGINAL")
    v.add_argument("input", metavar="FILE.apca")
    v.add_argument("--json", action="store_true", help="print JSON instead of a table")
    v.set_defaults(run=_eval)

    m = add_command(sub, "demo", help="encode and decode a built-in procedural animation")
    m.add_argument(
        "-o",
        "--output",
        metavar="DIR",
        help="also write the original (.npz) and the .apca files here",
    )
    m.add_argument("--frames", type=int, default=120, metavar="F", help="number of frames, >= 1")
    m.set_defaults(run=_demo)
    _batch_commands(sub)
    return p


def _batch_commands(sub: Any) -> None:
    """encode-many, decode-many, eval-many: one Dask task per clip (codec/apca/_batch.py)."""
    e = add_command(
        sub,
        "encode-many",
        help="compress a library of animations on Dask, resumably",
        description=(
            "Compress every input (files, folders, or quoted glob patterns such as "
            "'caches/**/*.pc2') into OUT/, one Dask task per clip, each under its path below "
            "the inputs' common folder with the suffix .apca. OUT/manifest.json records each "
            "clip; a re-run skips what is done and redoes what changed (content or options). "
            "A clip that fails is reported and the others go on; the exit code is then 1."
        ),
    )
    e.add_argument("inputs", nargs="+", metavar="GLOB")
    e.add_argument("-o", "--output", required=True, metavar="OUT/")
    _quality_options(e)
    _stream_options(e, automatic=f"{apca.BATCH_STREAM_BYTES >> 20} MiB per clip")
    _cluster_options(e)
    d = add_command(
        sub,
        "decode-many",
        help="decode a library of .apca files on Dask, resumably",
        description=(
            "Decode every .apca input (files or quoted glob patterns) into OUT/ as point "
            "caches, one Dask task per clip, with a resumable OUT/manifest.json."
        ),
    )
    d.add_argument("inputs", nargs="+", metavar="GLOB")
    d.add_argument("-o", "--output", required=True, metavar="OUT/")
    d.add_argument(
        "--format", choices=(".npz", ".pc2", ".mdd"), default=".npz", help="output format"
    )
    d.add_argument(
        "--frames",
        type=_frame_range,
        metavar="A:B",
        help="decode only frames [A, B) of each clip, B may be empty (default: all)",
    )
    _cluster_options(d)
    v = add_command(
        sub,
        "eval-many",
        help="KG, RMS and max error of a library against its inputs",
        description="Evaluate every clip of an encode-many manifest against its input, on Dask.",
    )
    v.add_argument("manifest", metavar="OUT/|MANIFEST")
    _cluster_options(v)
    e.set_defaults(run=_encode_many)
    d.set_defaults(run=_decode_many)
    v.set_defaults(run=_eval_many)


def _cluster_options(c: argparse.ArgumentParser) -> None:
    where = c.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=_count,
        metavar="N",
        help="worker processes of a local Dask cluster, >= 1 (default: the CPUs available)",
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDR",
        help="a running Dask scheduler instead, e.g. tcp://10.0.0.5:8786",
    )
    c.add_argument("--report", metavar="R.json", help="write a JSON report of every clip")
    c.add_argument("--json", action="store_true", help="print the JSON report instead of a summary")


def _quality_options(e: argparse.ArgumentParser) -> None:
    """The quality and content options of `encode`, shared by `encode-many`."""
    q = e.add_mutually_exclusive_group()
    q.add_argument(
        "--bases",
        type=_bases,
        metavar="KX,KY,KZ",
        help="PCA bases per axis, each in [0, min(F, V)] (default: chosen by --kg)",
    )
    q.add_argument(
        "--kg",
        type=_positive,
        metavar="T",
        help=(
            "target KG error in percent, > 0: the smallest file with KG <= T (default "
            f"{apca.DEFAULT_KG} when no other target is given)"
        ),
    )
    q.add_argument(
        "--bpvf",
        type=_positive,
        metavar="B",
        help=(
            "size budget in bits per vertex per frame, > 0, e.g. 2: the least KG whose whole "
            "file fits"
        ),
    )
    q.add_argument(
        "--max-error",
        type=_positive,
        metavar="E",
        help=(
            "bound on every vertex's error as a fraction of the bounding-box diagonal, > 0, "
            "e.g. 0.001"
        ),
    )
    e.add_argument(
        "--bits",
        type=int,
        default=apca.DEFAULT_BITS,
        metavar="B",
        help="with --bases: quantisation precision of bases and coefficients, 4..20",
    )
    e.add_argument(
        "--no-affine", action="store_true", help="skip the per-frame affine normalisation"
    )
    e.add_argument(
        "--no-faces",
        action="store_true",
        help=(
            "leave out the input's faces (the optional FACES chunk): a vertex cache whose mesh "
            "lives elsewhere, as with .pc2/.mdd input"
        ),
    )
    e.add_argument(
        "--reorder",
        action="store_true",
        help=(
            "renumber the vertices in the connectivity coder's traversal order (faces about 3x "
            "smaller; decoded vertices come in that order, apca.traversal_order gives it; "
            "needs faces and a --kg/--bpvf/--max-error target; default: keep the input's order)"
        ),
    )
    e.add_argument(
        "--skin",
        type=_skin_option,
        metavar="N|auto|keep",
        help=(
            "skinned mode (format 1.4: bones, weights and joint tracks, the corrective shapes "
            "coded in rest space): N >= 1 forces N bones (jaxsimp.skin_decompose, 4 influences), "
            f"0 forbids it, 'auto' lets the rate-distortion search choose among "
            f"{'/'.join(map(str, apca.SKIN_BONES))} bones and blend shapes (the smaller file "
            "wins); 'keep' (USD input with a UsdSkel skeleton) offers the stage's own skeleton, "
            "weights and joint tracks (apca.read_usd_skinning) as the skinned candidate beside "
            "blend shapes, no decomposition; a stage whose skeleton the codec cannot hold (no "
            "skeleton, a scaled or sheared joint, dual-quaternion skinning) falls back to blend "
            "shapes of its baked frames, with a note on stderr (keep never decomposes: that can "
            "take minutes); 'auto' does not look at the stage's skeleton (its search stays the "
            "same whatever the input); needs a --kg/--bpvf/--max-error target and the "
            "in-memory encoder (no --stream); default: blend shapes (the decomposition costs time)"
        ),
    )
    e.add_argument("--no-skin", dest="skin", action="store_const", const=0, help="same as --skin 0")
    e.add_argument(
        "--fps",
        type=_positive,
        metavar="N",
        help="frame rate, > 0 (default: from the input, else 24)",
    )


def _skin_option(text: str) -> int | str:
    if text in ("auto", "keep"):
        return text
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise argparse.ArgumentTypeError(
            f"expected a bone count >= 0, 'auto' or 'keep', got {text!r}"
        )
    return n


def _stream_options(e: argparse.ArgumentParser, *, automatic: str) -> None:
    """`--stream` and `--chunk`, shared by `encode` and `encode-many`."""
    e.add_argument(
        "--stream",
        action="store_true",
        help=(
            "read the input in chunks of frames, in several passes (apca.encode_chunks): memory "
            f"stays flat as F grows; automatic above {automatic} of float32 frames"
        ),
    )
    e.add_argument(
        "--chunk",
        type=_count,
        default=64,
        metavar="N",
        help="with --stream: frames per chunk, >= 1",
    )


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _count(text: str) -> int:
    if not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return int(text)


def _bases(text: str) -> tuple[int, int, int]:
    parts = text.split(",")
    if len(parts) != 3 or not all(p.strip().isdigit() for p in parts):
        raise argparse.ArgumentTypeError(
            f"expected three non-negative integers KX,KY,KZ, got {text!r}"
        )
    return tuple(int(p) for p in parts)  # type: ignore[return-value]


def _frame_range(text: str) -> tuple[int, int | None]:
    a, sep, b = text.partition(":")
    if not sep or not a.strip().isdigit() or (b.strip() and not b.strip().isdigit()):
        raise argparse.ArgumentTypeError(
            f"expected A:B with non-negative integers (B may be empty), got {text!r}"
        )
    return int(a), int(b) if b.strip() else None


def _is_usd(path: str) -> bool:
    return pathlib.Path(path).suffix.lower() in (".usd", ".usda", ".usdc", ".usdz")


def _read_input(
    path: str, *, prim: str | None = None, frames: tuple[int, int | None] | None = None
) -> apca.Animation:
    """An animation file, or a USD stage evaluated by apca.read_usd_animation."""
    if _is_usd(path):
        return apca.read_usd_animation(path, prim=prim, frames=frames)
    if prim or frames:
        raise ValueError("--prim and --frames apply to USD input only")
    return apca.read_animation(path)


def _encode(args) -> int:
    import jaxsimp  # its error metrics and test clips, on first use

    check_output(args.output, inputs=[args.input], suffixes=(".apca",))
    check_output(args.report, inputs=[args.input], outputs=[args.output], what="--report")
    plain = not (
        _is_usd(args.input) or args.prim or args.frames or args.bases
    )  # what --stream can read
    skinned = args.skin not in (None, 0)
    if args.stream and skinned:
        raise ValueError(
            "--skin needs the in-memory encoder: the streaming encoder (--stream) has no skinned "
            "mode; drop --stream or pass --no-skin"
        )
    if args.stream or (plain and not skinned and _frame_bytes(args.input) > STREAM_BYTES):
        if args.refine:
            raise ValueError("--refine needs the frames in memory: not with --stream")
        return _encode_stream(args)
    t0 = time.perf_counter()
    anim = _read_input(args.input, prim=args.prim, frames=args.frames)
    skin = args.skin
    if skin == "keep":
        skin = _stage_skinning(args)
    t_read = time.perf_counter() - t0
    fps = args.fps or anim.fps or 24.0
    t0 = time.perf_counter()
    with steps(7) as step:
        data = apca.encode(
            anim.frames,
            faces=None if args.no_faces else anim.faces,
            fps=fps,
            bases=args.bases,
            kg=args.kg,
            bpvf=args.bpvf,
            max_error=args.max_error,
            bits=args.bits,
            affine=not args.no_affine,
            reorder=args.reorder,
            refine=args.refine,
            skin=skin,
            progress=step,
            note=lambda text: step(f"rate-distortion search, {text}", step=0),
        )
    t_encode = time.perf_counter() - t0
    apca.write(args.output, data)
    summary = apca.info(data)
    original = anim.frames
    if args.reorder:  # the decoder returns the vertices in traversal order
        original = original[:, apca.traversal_order(anim.faces, original.shape[1])]
    errors = jaxsimp.animation_errors(original, apca.decode_frames(apca.decode(data)))
    report = {
        "input": args.input,
        "output": args.output,
        **summary,
        "errors_percent": errors,
        "seconds": {"read": t_read, "encode": t_encode},
    }
    write_report(args.report, report)
    b = summary["bases"]
    bones = summary["skin"]
    print(
        f"{args.output}: {summary['bytes']} bytes, {summary['bpvf']:.3f} bpvf, bases "
        f"{b['x']},{b['y']},{b['z']}, "
        + (f"skin {bones['B']} bones × {bones['K']} influences, " if bones else "")
        + f"KG {errors['kg']:.4f} %, RMS {errors['rms']:.4f} %, max {errors['max']:.4f} % "
        f"({t_encode:.2f} s)"
    )
    return 0


def _stage_skinning(args) -> apca.UsdSkinning | None:
    """`--skin keep`: the input stage's skinning, or None (blend shapes, with a note) where it
    has none the codec can hold."""
    if not _is_usd(args.input):
        raise ValueError(f"--skin keep needs a USD input with a UsdSkel skeleton, got {args.input}")
    try:
        return apca.read_usd_skinning(args.input, prim=args.prim, frames=args.frames)
    except apca.ApcaError as error:
        print(
            f"apca encode: note: {error}; encoding the baked frames with blend shapes (--skin "
            "auto would decompose them)",
            file=sys.stderr,
        )
        return None


def _frame_bytes(path: str) -> int:
    head = apca.read_animation_header(path)
    return 12 * head.n_frames * head.n_vertices


def _encode_stream(args) -> int:
    if _is_usd(args.input) or args.prim or args.frames:
        raise ValueError("--stream reads .npz, PC2, MDD or OBJ input (no USD, --prim or --frames)")
    if args.bases is not None:
        raise ValueError(
            "--stream needs a quality or size target (--kg, --bpvf, --max-error), not --bases"
        )
    head = apca.read_animation_header(args.input)
    t0 = time.perf_counter()
    with _passes() as (progress, names):
        data = apca.encode_chunks(
            lambda: apca.iter_animation_chunks(args.input, args.chunk),
            n_frames=head.n_frames,
            faces=None if args.no_faces else head.faces,
            fps=args.fps or head.fps or 24.0,
            kg=args.kg,
            bpvf=args.bpvf,
            max_error=args.max_error,
            affine=not args.no_affine,
            reorder=args.reorder,
            progress=progress,
        )
    t_encode = time.perf_counter() - t0
    apca.write(args.output, data)
    summary = apca.info(data)
    chunks = apca.iter_animation_chunks(args.input, args.chunk)
    if args.reorder:
        order = apca.traversal_order(head.faces, head.n_vertices)
        chunks = (c[:, order] for c in chunks)
    errors = apca.streamed_errors(chunks, apca.decode(data))
    report = {
        "input": args.input,
        "output": args.output,
        **summary,
        "errors_percent": errors,
        "passes": len(names),
        "chunk_frames": args.chunk,
        "seconds": {"encode": t_encode},
    }
    write_report(args.report, report)
    b = summary["bases"]
    print(
        f"{args.output}: {summary['bytes']} bytes, {summary['bpvf']:.3f} bpvf, bases "
        f"{b['x']},{b['y']},{b['z']}, "
        f"KG {errors['kg']:.4f} %, RMS {errors['rms']:.4f} %, max {errors['max']:.4f} % "
        f"({t_encode:.2f} s, {len(names)} passes of {args.chunk}-frame chunks)"
    )
    return 0


@contextlib.contextmanager
def _passes() -> Iterator[Any]:
    """A progress bar per pass of apca.encode_chunks, and the names of the passes seen."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bars = _console(stderr=True)
    bars.quiet = not bars.is_terminal  # a bar cannot redraw off a terminal: show none
    with Progress(
        TextColumn("{task.description:<32}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} frames"),
        TimeElapsedColumn(),
        console=bars,
        transient=True,
    ) as bar:
        tasks: dict[str, Any] = {}

        def update(name: str, done: int, total: int) -> None:
            if name not in tasks:
                tasks[name] = bar.add_task(name, total=total or None)
            bar.update(tasks[name], completed=done, total=total or None)

        yield update, tasks


def _decode(args) -> int:
    folder = _is_folder_output(args.output)
    check_output(
        args.output,
        inputs=[args.input],
        suffixes=CACHE_SUFFIXES + USD_SUFFIXES + GLTF_SUFFIXES,
        formats=DECODE_FORMATS,
        folder=folder,
    )
    if folder and os.path.ismount(args.output):  # a folder of frames replaces the output folder
        raise OSError(f"{args.output}: is a mount point; give a folder inside it")
    check_output(args.report, inputs=[args.input], outputs=[args.output], what="--report")
    t0 = time.perf_counter()
    record = apca.read(args.input)
    start, stop = args.frames or (0, None)
    frames = apca.decode_frames(record, start, stop)
    if _is_usd(args.output) or _is_gltf(args.output):
        clip = _clip_record(record, start, record.n_frames if stop is None else stop)
        if _is_gltf(args.output):
            apca.to_gltf(clip, args.output)
        else:
            apca.to_usd(
                clip,
                args.output,
                up_axis=args.up_axis,
                meters_per_unit=args.meters_per_unit,
                time_code_start=start,
            )
    else:
        apca.write_animation(
            args.output, frames, faces=record.faces, fps=record.fps, start_frame=start
        )
    seconds = time.perf_counter() - t0
    write_report(
        args.report,
        {
            "input": args.input,
            "output": args.output,
            "frames": int(frames.shape[0]),
            "vertices": int(frames.shape[1]),
            "seconds": seconds,
        },
    )
    print(f"{args.output}: {frames.shape[0]} frames × {frames.shape[1]} vertices ({seconds:.2f} s)")
    return 0


def _is_gltf(path: str) -> bool:
    return pathlib.Path(path).suffix.lower() in GLTF_SUFFIXES


def _clip_record(record: apca.Record, start: int, stop: int) -> apca.Record:
    """The record's frames [start, stop): every per-frame track sliced, the shapes shared."""
    skin = record.skin
    if skin is not None:
        skin = dataclasses.replace(
            skin, rotations=skin.rotations[start:stop], translations=skin.translations[start:stop]
        )
    return dataclasses.replace(
        record,
        coeffs=tuple(c[start:stop] for c in record.coeffs),
        affine=record.affine[start:stop],
        skin=skin,
    )


def _is_folder_output(path: str) -> bool:
    """Whether `apca decode -o path` writes a folder of OBJ frames (as apca.write_animation)."""
    p = pathlib.Path(path)
    return p.suffix == "" or path.endswith(("/", os.sep)) or p.is_dir()


def _read_bytes(path: str) -> bytes:
    try:
        return pathlib.Path(path).read_bytes()
    except OSError as err:
        raise apca.ApcaError(f"{path}: cannot read ({err.strerror or err})") from err


def _info(args) -> int:
    if os.path.isdir(args.input) or args.input.endswith(".json"):
        return _library_info(args)
    data = _read_bytes(args.input)
    try:
        summary = apca.info(data)
    except apca.ApcaError as err:
        raise type(err)(f"{args.input}: {err}") from err
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    b = summary["bases"]
    print(
        f"{args.input}: .apca {summary['version']}, {summary['frames']} frames × "
        f"{summary['vertices']} vertices, "
        f"{summary['faces']} faces, {summary['fps']:g} fps, bases {b['x']},{b['y']},{b['z']}, "
        f"affine {summary['affine']}, entropy codec {summary['entropy']}"
        + (f", faces codec {summary['faces_codec']}" if summary["faces_codec"] else "")
        + (" (vertices in traversal order, --reorder)" if summary["reordered"] else "")
        + (
            f", skin {summary['skin']['B']} bones × {summary['skin']['K']} influences"
            if summary["skin"]
            else ""
        )
        + (
            f", joint keys every {summary['skin']['keys']} frames"  # 1.6
            if summary["skin"] and "keys" in summary["skin"]
            else ""
        )
    )
    from rich.table import Table

    table = Table("chunk", "offset", "bytes", "required")
    for c in summary["chunks"]:
        table.add_row(
            c["type"], str(c["offset"]), str(c["bytes"]), "yes" if c["required"] else "no"
        )
    _console().print(table)
    print(
        f"{summary['bytes']} bytes, {summary['bpvf']:.3f} bpvf "
        f"({summary['bpvf_without_faces']:.3f} without faces)"
    )
    return 0


def _library_info(args) -> int:
    summary = apca.library_info(args.input)
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    from rich.table import Table

    table = Table("clip", "frames", "vertices", "bytes", "bpvf", "KG %", "RMS %", "max %")
    fmt = lambda v, spec: "-" if v is None else format(v, spec)  # noqa: E731
    for c in summary["per_clip"]:
        e = c["errors_percent"] or {}
        table.add_row(
            c["output"],
            str(c["frames"]),
            str(c["vertices"]),
            str(c["bytes"]),
            fmt(c["bpvf"], ".3f"),
            fmt(e.get("kg"), ".4f"),
            fmt(e.get("rms"), ".4f"),
            fmt(e.get("max"), ".4f"),
        )
    _console().print(table)
    print(_library_line(args.input, summary))
    return 0


def _library_line(where: str, s: dict[str, Any]) -> str:
    if not s["ok"]:
        return f"{where}: {s['clips']} clips, none encoded"
    return (
        f"{where}: {s['ok']} of {s['clips']} clips, {s['frames']} frames, {s['bytes']} bytes, "
        f"{s['bpvf']:.3f} bpvf, {s['ratio']:.1f}× smaller than raw float32 "
        f"({s['raw_float32_bytes']} bytes)"
    )


def _eval(args) -> int:
    import jaxsimp  # its error metrics and test clips, on first use

    original = _read_input(args.original).frames
    record = apca.read(args.input)
    if (record.n_frames, record.n_vertices) != original.shape[:2]:
        raise apca.ApcaError(
            f"{args.input} holds {record.n_frames} frames × {record.n_vertices} vertices, "
            f"{args.original} {original.shape[0]} × {original.shape[1]}"
        )
    errors = jaxsimp.animation_errors(original, apca.decode_frames(record))
    size = pathlib.Path(args.input).stat().st_size
    report = {
        "original": args.original,
        "file": args.input,
        "bytes": size,
        "bpvf": jaxsimp.bpvf(size, *original.shape[:2]),
        **errors,
    }
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(
            f"KG {errors['kg']:.4f} %  RMS {errors['rms']:.4f} %  max {errors['max']:.4f} %  "
            f"{report['bpvf']:.3f} bpvf ({size} bytes)"
        )
    return 0


def _inputs(patterns: list[str]) -> list[str]:
    """Files and folders named, quoted glob patterns expanded (recursive `**`), in order."""
    found: dict[str, None] = {}
    for pattern in patterns:
        if any(c in pattern for c in "*?["):
            matches = sorted(glob.glob(pattern, recursive=True))
            if not matches:
                raise ValueError(f"{pattern}: the pattern matches no file")
        else:
            matches = [pattern]
        found.update(dict.fromkeys(matches))
    return list(found)


def _batch_run(args, command: str, total: int, run) -> int:
    """Run a batch with a progress bar over its clips; print failures, a summary, a report."""
    done = [0]

    with steps(total) as step:

        def progress(entry: dict[str, Any]) -> None:
            done[0] += 1
            step(f"{done[0]}/{total} {pathlib.Path(entry['input']).name}")

        result = run(progress)
    failed = result.failed
    for c in failed:  # one line each, naming the clip once
        where = "" if c["error"].startswith(c["input"]) else f"{c['input']}: "
        print(f"apca {command}: {where}{c['error']}", file=sys.stderr)
    report = {
        "command": command,
        "manifest": None if result.manifest is None else os.fspath(result.manifest),
        "clips": len(result.clips),
        "done": len(result.clips) - len(failed) - result.skipped,
        "skipped": result.skipped,
        "failed": len(failed),
        "entries": result.clips,
    }
    write_report(args.report, report)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        where = "" if result.manifest is None else f"; manifest {result.manifest}"
        print(
            f"{len(result.clips)} clips: {report['done']} done, {report['skipped']} skipped "
            f"(done before), {report['failed']} failed{where}"
        )
    return 1 if failed else 0


def _batch_output(args, inputs: list[str]) -> None:
    check_output(args.output, inputs=inputs, folder=True)
    check_output(args.report, inputs=inputs, what="--report")


def _encode_many(args) -> int:
    if args.skin == "keep":
        raise ValueError("--skin keep applies to `apca encode` of one USD stage, not encode-many")
    inputs = _inputs(args.inputs)
    _batch_output(args, inputs)
    options = dict(
        kg=args.kg,
        bpvf=args.bpvf,
        max_error=args.max_error,
        bases=args.bases,
        bits=args.bits if args.bases is not None else None,
        affine=not args.no_affine,
        faces=not args.no_faces,
        fps=args.fps,
        reorder=args.reorder,
        skin=args.skin,
        stream=args.stream,
        chunk=args.chunk,
        workers=args.workers,
        scheduler=args.scheduler,
    )
    code = _batch_run(
        args,
        "encode-many",
        len(inputs),
        lambda progress: apca.encode_many(inputs, args.output, progress=progress, **options),
    )
    if not args.json:
        print(_library_line(args.output, apca.library_info(args.output)))
    return code


def _decode_many(args) -> int:
    inputs = _inputs(args.inputs)
    _batch_output(args, inputs)
    return _batch_run(
        args,
        "decode-many",
        len(inputs),
        lambda progress: apca.decode_many(
            inputs,
            args.output,
            suffix=args.format,
            frames=args.frames,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=progress,
        ),
    )


def _eval_many(args) -> int:
    total = len([c for c in apca.read_manifest(args.manifest)["clips"] if c["status"] == "ok"])
    check_output(args.report, what="--report")
    return _batch_run(
        args,
        "eval-many",
        total,
        lambda progress: apca.eval_many(
            args.manifest, workers=args.workers, scheduler=args.scheduler, progress=progress
        ),
    )


def _demo(args) -> int:
    import jaxsimp  # its error metrics and test clips, on first use

    if args.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {args.frames}")
    out = check_output(args.output, folder=True)
    frames, faces = jaxsimp.procedural_animation(
        n_frames=args.frames, rings=32, segments=24, shear=0.1
    )
    n_frames, n_vertices = frames.shape[:2]
    print(
        f"procedural skinned tube: {n_frames} frames × {n_vertices} vertices, bending, spinning, "
        "translating, scaling"
    )
    if out:
        out.mkdir(exist_ok=True)
        apca.write_animation(out / "original.npz", frames, faces=faces, fps=24.0)
    from rich.table import Table

    table = Table(
        "target KG %", "bytes", "bpvf", "ratio", "KG %", "RMS %", "max %", "encode s", "decode s"
    )
    for kg in (1.0, 0.5, 0.1):
        t0 = time.perf_counter()
        data = apca.encode(frames, faces=faces, kg=kg)
        t1 = time.perf_counter()
        decoded = apca.decode_frames(apca.decode(data))
        t2 = time.perf_counter()
        err = jaxsimp.animation_errors(frames, decoded)
        if out:
            apca.write(out / f"kg{kg:g}.apca", data)
        rate = jaxsimp.bpvf(len(data), n_frames, n_vertices)
        table.add_row(
            f"{kg:g}",
            str(len(data)),
            f"{rate:.3f}",
            f"{96 / rate:.1f}×",
            f"{err['kg']:.4f}",
            f"{err['rms']:.4f}",
            f"{err['max']:.4f}",
            f"{t1 - t0:.2f}",
            f"{t2 - t1:.3f}",
        )
    _console().print(table)
    print(
        "errors: KG (Karni & Gotsman 2004); RMS and max in percent of the bounding-box "
        "diagonal; ratio against raw float32 (96 bpvf)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
