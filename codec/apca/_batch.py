"""Libraries of clips on Dask: encode, decode and evaluate many files, one task per clip.

Each clip is one `dask.distributed` task (a `LocalCluster` of processes by default, any
scheduler address or the caller's own `Client` otherwise). A worker process imports NumPy, JAX
and the codec once and keeps its compiled kernels for the clips that follow, which is where the
batch gains over one `apca encode` process per clip. A task calls the public entry points
(`encode`, `encode_chunks` above `stream_bytes` of float32 frames, so a worker's memory stays
bounded, `decode_frames`, `write_animation`) and returns one manifest entry; a clip that fails
becomes an entry with status "failed" and its one-line error, and the batch goes on.

The manifest (`OUT/manifest.json`) is the batch's memory. Each entry holds the input, the
SHA-256 of its content, the options that shape the output, the output and its size, and the
figures of the run (bpvf; KG, RMS and max error in percent as `apca eval` reports them;
seconds). A re-run skips a clip whose entry
is "ok" with the same content hash and options and whose output is still there with its
recorded size; it redoes every other clip. Outputs and the manifest are written atomically
(a temporary sibling, then a rename), so a killed batch leaves no half file: a clip finished
but not yet in the manifest is encoded again, to the same bytes (the encoder is
deterministic). The manifest is rewritten after each finished clip, unless writing it takes
more than 1/20 of the time since the previous write (then less often, and at the end): for a
library of thousands of clips, so that rewriting it stays a small part of the run.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import pathlib
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from ._errors import ApcaError

MANIFEST = "manifest.json"
MANIFEST_VERSION = 1
BATCH_STREAM_BYTES = 256 << 20  # float32 frames of one clip above this go through encode_chunks
DECODE_SUFFIXES = (".npz", ".pc2", ".mdd")
_USD_SUFFIXES = (".usd", ".usda", ".usdc", ".usdz")
_HASH_BLOCK = 1 << 20
_WRITE_SHARE = 20  # the manifest is rewritten when >= 20x its last write time has passed

Progress = Callable[[dict[str, Any]], None]


@dataclasses.dataclass(frozen=True)
class BatchResult:
    """What a batch did.

    Attributes:
        clips: one manifest entry per input, in input order (dicts: "input", "status" "ok" or
            "failed", "error" when failed, "skipped" True when a previous run had done it, and
            the command's figures).
        manifest: the manifest file written, or None (`eval_many` writes none).
    """

    clips: list[dict[str, Any]]
    manifest: pathlib.Path | None

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [c for c in self.clips if c["status"] != "ok"]

    @property
    def skipped(self) -> int:
        return sum(1 for c in self.clips if c.get("skipped"))


def encode_many(
    paths: Sequence[str | os.PathLike],
    out_dir: str | os.PathLike,
    *,
    client: Any = None,
    workers: int | None = None,
    scheduler: str | None = None,
    kg: float | None = None,
    bpvf: float | None = None,
    max_error: float | None = None,
    bases: tuple[int, int, int] | None = None,
    bits: int | None = None,
    affine: bool = True,
    faces: bool = True,
    fps: float | None = None,
    reorder: bool = False,
    skin: int | str | None = None,
    stream: bool = False,
    stream_bytes: int = BATCH_STREAM_BYTES,
    chunk: int = 64,
    progress: Progress | None = None,
) -> BatchResult:
    """Encode many animation files into OUT_DIR, one Dask task per clip, resumably.

    Args:
        paths: the inputs, each anything `apca.read_animation` reads (or a USD stage); each is
            written to OUT_DIR under its path relative to the inputs' common folder, with the
            suffix .apca (e.g. caches/a/walk.pc2 -> OUT/a/walk.apca).
        out_dir: the output folder (created when missing; its parent must exist); it holds the
            manifest, `manifest.json`.
        client: a `distributed.Client` to run on (the caller keeps it); else one is made:
        workers: with no client, the size of a new `LocalCluster` of single-threaded worker
            processes, >= 1 (default: the CPUs this process may use).
        scheduler: with no client, the address of a running scheduler instead, e.g.
            "tcp://10.0.0.5:8786"; exclusive with `workers`. Workers elsewhere must see the
            inputs and the output folder under the same absolute paths (a shared file system).
        kg, bpvf, max_error, bases, bits, affine, fps: as in `apca.encode` (at most one target;
            KG 0.5 % when none is given; fps None: the input's rate, else 24).
        faces: keep the input's faces (False: leave them out, as `apca encode --no-faces`).
        reorder: renumber each clip's vertices in the connectivity coder's traversal order, as
            `apca encode --reorder` (needs faces and a target; errors are measured against the
            input in that order).
        stream: encode every clip with `apca.encode_chunks` (not with `bases`).
        stream_bytes: clips whose float32 frames (12 · F · V bytes) exceed this go through
            `apca.encode_chunks` even without `stream`, e.g. 256 MiB (the default), >= 0.
        chunk: frames per chunk when streaming, >= 1.
        progress: called with each clip's entry as it finishes (in completion order).

    Returns:
        A `BatchResult`; clips that failed are in `.failed`, nothing is raised for them.

    Raises:
        ValueError: bad options (checked before any work), or two inputs that map to one output.
    """
    from ._encode import DEFAULT_BITS, check_targets
    from ._search import DEFAULT_KG

    check_targets(
        fps=24.0 if fps is None else fps, bases=bases, kg=kg, bpvf=bpvf, max_error=max_error
    )
    if bases is not None and (len(bases) != 3 or any(int(k) < 0 for k in bases)):
        raise ValueError(f"bases must be three integers >= 0, got {bases!r}")
    if bits is not None and bases is None:
        raise ValueError(f"bits applies with bases only, got bits={bits!r} without bases")
    if stream and bases is not None:
        raise ValueError("stream needs a quality or size target (kg, bpvf, max_error), not bases")
    if reorder and (bases is not None or not faces):
        raise ValueError(
            "reorder needs faces and a quality or size target (kg, bpvf, max_error), got "
            f"bases={bases!r}, faces={faces!r}"
        )
    if skin not in (None, "auto") and (
        isinstance(skin, bool) or not isinstance(skin, int) or skin < 0
    ):
        raise ValueError(f"skin must be None, 'auto' or a bone count >= 0, got {skin!r}")
    if skin not in (None, 0) and (stream or bases is not None):
        raise ValueError(
            f"skin={skin!r} needs the in-memory encoder and a quality or size target: the "
            "streaming encoder (stream) and bases have no skinned mode; pass skin=0"
        )
    _check_count(chunk, "chunk")
    if isinstance(stream_bytes, bool) or not isinstance(stream_bytes, int) or stream_bytes < 0:
        raise ValueError(f"stream_bytes must be an integer >= 0, got {stream_bytes!r}")
    if kg is None and bpvf is None and max_error is None and bases is None:
        kg = DEFAULT_KG
    # The options that shape the bytes, as the manifest's JSON stores them (tuples as lists),
    # so that a re-run compares like with like.
    options = {
        "kg": kg,
        "bpvf": bpvf,
        "max_error": max_error,
        "bases": None if bases is None else [int(k) for k in bases],
        "bits": None if bases is None else (DEFAULT_BITS if bits is None else int(bits)),
        "affine": bool(affine),
        "faces": bool(faces),
        "fps": None if fps is None else float(fps),
        "reorder": bool(reorder),
        "stream": bool(stream),
        "stream_bytes": stream_bytes,
        # Only when given: the manifests of libraries encoded before the skinned mode still match.
        **({} if skin is None else {"skin": skin}),
    }
    options = json.loads(json.dumps(options))
    return _batch(
        "encode",
        _encode_clip,
        paths,
        out_dir,
        ".apca",
        options,
        extra={"chunk": chunk},
        client=client,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
    )


def decode_many(
    paths: Sequence[str | os.PathLike],
    out_dir: str | os.PathLike,
    *,
    suffix: str = ".npz",
    frames: tuple[int, int | None] | None = None,
    client: Any = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> BatchResult:
    """Decode many .apca files into OUT_DIR as point caches, one Dask task per clip, resumably.

    Args:
        paths: .apca files; each is written under its path relative to their common folder
            with `suffix`.
        out_dir: the output folder (created when missing), with its own `manifest.json`.
        suffix: the output format, one of .npz, .pc2, .mdd (default .npz).
        frames: decode only frames [A, B) of each clip (B None: to the end), e.g. (0, 24).
        client, workers, scheduler, progress: as in `encode_many`.
    """
    if suffix not in DECODE_SUFFIXES:
        raise ValueError(f"suffix must be one of {', '.join(DECODE_SUFFIXES)}, got {suffix!r}")
    if frames is not None:
        start, stop = frames
        if start < 0 or (stop is not None and stop < start):
            raise ValueError(f"frames must be (A, B) with 0 <= A <= B or B None, got {frames}")
        frames = [int(start), None if stop is None else int(stop)]
    return _batch(
        "decode",
        _decode_clip,
        paths,
        out_dir,
        suffix,
        {"suffix": suffix, "frames": frames},
        client=client,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
    )


def eval_many(
    manifest: str | os.PathLike,
    *,
    client: Any = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Progress | None = None,
) -> BatchResult:
    """KG, RMS and max error of every clip of an `encode_many` manifest against its input.

    Args:
        manifest: the manifest file, or the folder that holds it.
        client, workers, scheduler, progress: as in `encode_many`.

    Returns:
        A `BatchResult` with one entry per clip of the manifest that was encoded ("input",
        "output", "bytes", "bpvf", "errors_percent", "seconds"); an input whose
        content changed since it was encoded, or that is gone, fails. Nothing is written.
    """
    path = manifest_path(manifest)
    entries = [c for c in read_manifest(path)["clips"] if c.get("status") == "ok"]
    folder = path.parent
    jobs = [{"entry": e, "out_dir": os.fspath(folder)} for e in entries]
    done = _run(jobs, _eval_clip, client, workers, scheduler, progress, on_done=None)
    return BatchResult(done, None)


def manifest_path(path: str | os.PathLike) -> pathlib.Path:
    """The manifest file named by `path`: the file itself, or `path/manifest.json`."""
    p = pathlib.Path(path)
    return p / MANIFEST if p.is_dir() else p


def read_manifest(path: str | os.PathLike) -> dict[str, Any]:
    """A manifest's content: {"apca_manifest": 1, "command": ..., "clips": [entries]}."""
    path = manifest_path(path)
    try:
        content = json.loads(path.read_text())
    except FileNotFoundError as err:
        raise ApcaError(f"{path}: no such manifest") from err
    except OSError as err:
        raise ApcaError(f"{path}: cannot read ({err.strerror or err})") from err
    except ValueError as err:
        raise ApcaError(f"{path}: not a manifest (invalid JSON: {err})") from err
    if (
        not isinstance(content, dict)
        or content.get("apca_manifest") != MANIFEST_VERSION
        or not isinstance(content.get("clips"), list)
        or not all(isinstance(c, dict) and "input" in c for c in content["clips"])
    ):
        raise ApcaError(
            f"{path}: not an apca manifest (expected an object with apca_manifest = "
            f"{MANIFEST_VERSION} and a list of clips)"
        )
    return content


def content_hash(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes, or of a folder's sorted file names and bytes (OBJ frames)."""
    p = pathlib.Path(path)
    h = hashlib.sha256()
    files = sorted(f for f in p.rglob("*") if f.is_file()) if p.is_dir() else [p]
    for f in files:
        if p.is_dir():
            h.update(os.fsencode(f.relative_to(p)) + b"\0")
        with open(f, "rb") as fh:
            while block := fh.read(_HASH_BLOCK):
                h.update(block)
    return h.hexdigest()


# -- the batch driver (client side) ---------------------------------------------------------


def _batch(
    command: str,
    task: Callable[[dict[str, Any]], dict[str, Any]],
    paths: Sequence[str | os.PathLike],
    out_dir: str | os.PathLike,
    suffix: str,
    options: dict[str, Any],
    *,
    extra: dict[str, Any] | None = None,
    client: Any,
    workers: int | None,
    scheduler: str | None,
    progress: Progress | None,
) -> BatchResult:
    if isinstance(paths, (str, os.PathLike)):
        raise TypeError(f"paths must be a sequence of paths, got the single path {paths!r}")
    inputs = [pathlib.Path(p).absolute() for p in paths]
    if not inputs:
        raise ValueError("paths must name at least one input, got none")
    if len(set(inputs)) != len(inputs):
        raise ValueError("paths name the same input twice")
    outputs = _output_names(inputs, suffix)
    out = pathlib.Path(out_dir)
    if not out.is_dir():
        out.mkdir()
    path = out / MANIFEST
    known: dict[str, dict[str, Any]] = {}
    if path.exists():
        content = read_manifest(path)
        if content.get("command") != command:
            raise ValueError(
                f"{path} is the manifest of {content.get('command')!r}, not of {command!r}; "
                "give another output folder"
            )
        known = {c["input"]: c for c in content["clips"]}
    jobs = [
        {
            "input": os.fspath(i),
            "output": o,
            "out_dir": os.fspath(out.absolute()),
            "options": options,
            "previous": known.get(os.fspath(i)),
            **(extra or {}),
        }
        for i, o in zip(inputs, outputs)
    ]
    writer = _ManifestWriter(path, command, known)
    try:
        done = _run(jobs, task, client, workers, scheduler, progress, on_done=writer.add)
    finally:  # also on Ctrl-C: what finished stays recorded
        writer.write()
    return BatchResult(done, path)


def _output_names(inputs: list[pathlib.Path], suffix: str) -> list[str]:
    """Outputs relative to the output folder: each input's path below the inputs' common
    folder, with `suffix`."""
    root = pathlib.Path(os.path.commonpath([i.parent for i in inputs]))
    names = [os.fspath(i.relative_to(root).with_suffix(suffix)) for i in inputs]
    seen: dict[str, pathlib.Path] = {}
    for i, n in zip(inputs, names):
        if n in seen:
            raise ValueError(f"inputs {seen[n]} and {i} would both be written to {n}")
        seen[n] = i
    return names


class _ManifestWriter:
    """The manifest of the output folder: earlier entries, updated as clips finish."""

    def __init__(self, path: pathlib.Path, command: str, known: dict[str, dict[str, Any]]):
        self.path, self.command, self.entries = path, command, dict(known)
        self.last, self.cost = 0.0, 0.0

    def add(self, entry: dict[str, Any]) -> None:
        self.entries[entry["input"]] = {k: v for k, v in entry.items() if k != "skipped"}
        if time.perf_counter() - self.last >= _WRITE_SHARE * self.cost:
            self.write()

    def write(self) -> None:
        from ._files import atomic_write

        t0 = time.perf_counter()
        content = {
            "apca_manifest": MANIFEST_VERSION,
            "command": self.command,
            "clips": [self.entries[k] for k in sorted(self.entries)],
        }
        text = json.dumps(content, indent=1, sort_keys=True) + "\n"
        atomic_write(self.path, lambda fh: fh.write(text.encode()))
        self.last = time.perf_counter()
        self.cost = self.last - t0


def _run(
    jobs: list[dict[str, Any]],
    task: Callable[[dict[str, Any]], dict[str, Any]],
    client: Any,
    workers: int | None,
    scheduler: str | None,
    progress: Progress | None,
    *,
    on_done: Callable[[dict[str, Any]], None] | None,
) -> list[dict[str, Any]]:
    """Run task(job) for every job on Dask; entries in job order. A task that raised (a bug,
    a worker that died) becomes a failed entry too: the batch never stops for one clip."""
    if not jobs:
        return []
    from distributed import as_completed

    results: list[dict[str, Any] | None] = [None] * len(jobs)
    with _dask_client(client, workers, scheduler) as dask:
        futures = [dask.submit(task, job, pure=False) for job in jobs]
        where = {f.key: i for i, f in enumerate(futures)}
        for future in as_completed(futures):
            i = where[future.key]
            if future.status == "finished":
                entry = future.result()
            elif future.status == "error":
                err = future.exception()
                entry = _failed(jobs[i], f"{type(err).__name__}: {_one_line(err)}", 0.0)
            else:  # cancelled: its worker or the scheduler went away
                entry = _failed(jobs[i], f"the task was {future.status}", 0.0)
            results[i] = entry
            if on_done is not None:
                on_done(entry)
            if progress is not None:
                progress(entry)
            future.release()
    return results  # type: ignore[return-value]


@contextlib.contextmanager
def _dask_client(client: Any, workers: int | None, scheduler: str | None) -> Iterator[Any]:
    if client is not None:
        if workers is not None or scheduler is not None:
            raise ValueError("give client, or workers or scheduler, not both")
        yield client
        return
    from distributed import Client, LocalCluster

    if workers is not None and scheduler is not None:
        raise ValueError(f"give workers or scheduler, not both; got {workers} and {scheduler!r}")
    if scheduler is not None:
        with Client(scheduler) as dask:
            yield dask
        return
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    _check_count(workers, "workers")
    # Processes, one thread each: the codec's NumPy and JAX work holds the GIL in places, and
    # each clip is sequential. No dashboard; the scheduler's HTTP server (health, metrics)
    # moves to a free port when 8787 is taken, e.g. by another batch: no warning for that.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Port 8787 is already in use")
        cluster = LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
    with cluster, Client(cluster) as dask:
        yield dask


def _check_count(value: object, name: str) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


# -- the tasks (worker side) ----------------------------------------------------------------


def _clip_errors() -> tuple[type[BaseException], ...]:
    """What a bad clip raises: the library's errors, files, data-dependent misuse, memory."""
    from jaxsimp import JaxsimpError

    return (JaxsimpError, OSError, ValueError, TypeError, MemoryError)


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror and exc.filename is not None:
        return f"{os.fsdecode(exc.filename)}: {exc.strerror}"
    return " ".join(str(exc).split()) or type(exc).__name__


def _failed(job: dict[str, Any], error: str, seconds: float) -> dict[str, Any]:
    return {
        "input": job["input"],
        "output": job.get("output"),
        "options": job.get("options"),
        "status": "failed",
        "error": error,
        "seconds": seconds,
    }


def _previous_done(job: dict[str, Any], digest: str) -> bool:
    """Whether the previous run's entry still describes this clip and its output."""
    prev = job.get("previous")
    if not prev or prev.get("status") != "ok":
        return False
    if (prev.get("hash"), prev.get("options"), prev.get("output")) != (
        digest,
        job["options"],
        job["output"],
    ):
        return False
    out = pathlib.Path(job["out_dir"]) / job["output"]
    return out.is_file() and out.stat().st_size == prev.get("bytes")


@contextlib.contextmanager
def _clip(job: dict[str, Any], entry: dict[str, Any]) -> Iterator[None]:
    """Record the clip's warnings in its entry, and its failure instead of raising it."""
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        except _clip_errors() as err:
            entry.clear()
            entry.update(_failed(job, _one_line(err), time.perf_counter() - t0))
    if caught:
        entry["warnings"] = [_one_line(w.message) for w in caught]  # type: ignore[arg-type]
    entry.setdefault("seconds", time.perf_counter() - t0)


def _encode_clip(job: dict[str, Any]) -> dict[str, Any]:
    entry: dict[str, Any] = {}
    with _clip(job, entry):
        digest = content_hash(job["input"])
        if _previous_done(job, digest):
            return {**job["previous"], "skipped": True}
        entry.update(_encode_file(job, digest))
    return entry


def _encode_file(job: dict[str, Any], digest: str) -> dict[str, Any]:
    import apca
    import jaxsimp

    t0 = time.perf_counter()
    src, opts = job["input"], job["options"]
    usd = pathlib.Path(src).suffix.lower() in _USD_SUFFIXES
    head = None if usd else apca.read_animation_header(src)
    skin = opts.get("skin")
    streamed = head is not None and (
        opts["stream"]
        or (
            opts["bases"] is None
            and skin in (None, 0)
            and 12 * head.n_frames * head.n_vertices > opts["stream_bytes"]
        )
    )
    targets = {k: opts[k] for k in ("kg", "bpvf", "max_error")}
    if streamed:
        data = apca.encode_chunks(
            lambda: apca.iter_animation_chunks(src, job["chunk"]),
            n_frames=head.n_frames,
            faces=head.faces if opts["faces"] else None,
            fps=opts["fps"] or head.fps or 24.0,
            affine=opts["affine"],
            reorder=opts["reorder"],
            **targets,
        )
        chunks = apca.iter_animation_chunks(src, job["chunk"])
        if opts["reorder"]:  # the decoder returns the vertices in traversal order
            order = apca.traversal_order(head.faces, head.n_vertices)
            chunks = (c[:, order] for c in chunks)
        errors = apca.streamed_errors(chunks, apca.decode(data))
    else:
        anim = apca.read_usd_animation(src) if usd else apca.read_animation(src)
        data = apca.encode(
            anim.frames,
            faces=anim.faces if opts["faces"] else None,
            fps=opts["fps"] or anim.fps or 24.0,
            bases=None if opts["bases"] is None else tuple(opts["bases"]),
            **({} if opts["bits"] is None else {"bits": opts["bits"]}),
            affine=opts["affine"],
            reorder=opts["reorder"],
            **({} if skin is None else {"skin": skin}),
            **targets,
        )
        original = anim.frames
        if opts["reorder"]:
            original = original[:, apca.traversal_order(anim.faces, original.shape[1])]
        errors = jaxsimp.animation_errors(original, apca.decode_frames(apca.decode(data)))
    out = pathlib.Path(job["out_dir"]) / job["output"]
    out.parent.mkdir(parents=True, exist_ok=True)
    apca.write(out, data)
    summary = apca.info(data)
    return {
        "input": src,
        "hash": digest,
        "options": opts,
        "output": job["output"],
        "status": "ok",
        "bytes": summary["bytes"],
        "bpvf": summary["bpvf"],
        "frames": summary["frames"],
        "vertices": summary["vertices"],
        "bases": [summary["bases"][a] for a in "xyz"],
        "errors_percent": {k: errors[k] for k in ("kg", "rms", "max")},
        "streamed": bool(streamed),
        "seconds": time.perf_counter() - t0,
    }


def _decode_clip(job: dict[str, Any]) -> dict[str, Any]:
    import apca

    entry: dict[str, Any] = {}
    with _clip(job, entry):
        digest = content_hash(job["input"])
        if _previous_done(job, digest):
            return {**job["previous"], "skipped": True}
        t0 = time.perf_counter()
        record = apca.read(job["input"])
        start, stop = job["options"]["frames"] or (0, None)
        stop = record.n_frames if stop is None else min(stop, record.n_frames)
        frames = apca.decode_frames(record, min(start, stop), stop)
        out = pathlib.Path(job["out_dir"]) / job["output"]
        out.parent.mkdir(parents=True, exist_ok=True)
        apca.write_animation(out, frames, faces=record.faces, fps=record.fps, start_frame=start)
        entry.update(
            input=job["input"],
            hash=digest,
            options=job["options"],
            output=job["output"],
            status="ok",
            bytes=out.stat().st_size,
            frames=int(frames.shape[0]),
            vertices=int(frames.shape[1]),
            seconds=time.perf_counter() - t0,
        )
    return entry


def _eval_clip(job: dict[str, Any]) -> dict[str, Any]:
    import apca
    import jaxsimp

    e = job["entry"]
    entry: dict[str, Any] = {}
    with _clip({"input": e["input"], "output": e["output"]}, entry):
        t0 = time.perf_counter()
        if content_hash(e["input"]) != e["hash"]:
            raise ApcaError(f"{e['input']}: changed since it was encoded (content hash differs)")
        out = pathlib.Path(job["out_dir"]) / e["output"]
        chunks = apca.iter_animation_chunks(e["input"], 64)
        if e["options"].get("reorder"):  # the file holds the vertices in traversal order
            head = apca.read_animation_header(e["input"])
            order = apca.traversal_order(head.faces, head.n_vertices)
            chunks = (c[:, order] for c in chunks)
        errors = apca.streamed_errors(chunks, apca.read(out))
        size = out.stat().st_size
        entry.update(
            input=e["input"],
            output=e["output"],
            status="ok",
            bytes=size,
            bpvf=jaxsimp.bpvf(size, e["frames"], e["vertices"]),
            errors_percent={k: errors[k] for k in ("kg", "rms", "max")},
            seconds=time.perf_counter() - t0,
        )
    return entry


# -- library summary ------------------------------------------------------------------------


def library_info(path: str | os.PathLike) -> dict[str, Any]:
    """Totals and per-clip rate–distortion of a library: an `encode_many` manifest (or its
    folder), or a folder of .apca files without one (then no errors are known).

    Returns:
        A JSON-ready dict: "clips", "ok", "failed", "frames" (sum of F), "vertex_frames"
        (sum of V·F), "bytes", "raw_float32_bytes" (12 · sum of V·F), "ratio" (raw / bytes),
        "bpvf" (8 · bytes / sum of V·F), "worst_errors_percent" (the largest KG, RMS and max
        error of any clip), "per_clip": [{"output", "input", "frames", "vertices", "bytes",
        "bpvf", "errors_percent": {"kg", "rms", "max"} or None}] and "failed_clips".
    """
    p = pathlib.Path(path)
    if p.is_dir() and not (p / MANIFEST).exists():
        from ._decode import info

        rows = []
        for f in sorted(p.rglob("*.apca")):
            try:
                s = info(f.read_bytes())
            except ApcaError as err:
                raise type(err)(f"{f}: {err}") from err
            rows.append(
                {
                    "output": os.fspath(f.relative_to(p)),
                    "input": None,
                    "frames": s["frames"],
                    "vertices": s["vertices"],
                    "bytes": s["bytes"],
                    "bpvf": s["bpvf"],
                    "errors_percent": None,
                    "status": "ok",
                }
            )
        source = {"folder": os.fspath(p)}
    else:
        m = manifest_path(p)
        content = read_manifest(m)
        if content.get("command") != "encode":
            raise ApcaError(f"{m}: the manifest of {content.get('command')!r}, not of encode")
        rows = content["clips"]
        source = {"manifest": os.fspath(m)}
    ok = [r for r in rows if r.get("status") == "ok"]
    vf = sum(r["frames"] * r["vertices"] for r in ok)
    size = sum(r["bytes"] for r in ok)
    measured = [r["errors_percent"] for r in ok if r.get("errors_percent")]
    return {
        **source,
        "clips": len(rows),
        "ok": len(ok),
        "failed": len(rows) - len(ok),
        "frames": sum(r["frames"] for r in ok),
        "vertex_frames": vf,
        "bytes": size,
        "raw_float32_bytes": 12 * vf,
        "ratio": 12 * vf / size if size else None,
        "bpvf": 8 * size / vf if vf else None,
        "worst_errors_percent": (
            {k: max(e[k] for e in measured) for k in ("kg", "rms", "max")} if measured else None
        ),
        "per_clip": [
            {
                k: r.get(k)
                for k in (
                    "output",
                    "input",
                    "frames",
                    "vertices",
                    "bytes",
                    "bpvf",
                    "errors_percent",
                )
            }
            for r in ok
        ],
        "failed_clips": [
            {"input": r["input"], "error": r.get("error")} for r in rows if r.get("status") != "ok"
        ],
    }
