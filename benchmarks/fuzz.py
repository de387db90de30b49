"""Fuzzing harness over every reader of jaxsimp and apca, each input run in a memory-capped worker.

    OPENBLAS_NUM_THREADS=1 python benchmarks/fuzz.py [--seconds 60] [--seed 0] \
        [--rss-cap-mb 1024] [--timeout-s 5] [--targets apca-c1,anim-npz] [--json OUT]

The contract of every reader: on any input it returns a valid result (finite float32 frames
[F, V, 3] with F, V >= 1, int32 faces [T, 3] inside [0, V); points float32 [N, 3], normals of the
same shape, faces inside [0, N); points may hold NaN, as PointData promises no more) or raises
`jaxsimp.JaxsimpError` (`apca.ApcaError` is one). Any other exception (IndexError, struct.error,
zipfile errors, MemoryError under the cap, ...), a result that breaks the contract, a worker
that dies, or an input that runs past --timeout-s counts against the reader.

Inputs start from small seed files (spec/vectors/*.apca for codecs 1-3; files written with
`apca.write_animation`, `apca.to_usd` and `jaxsimp.write_points`) and are mutated by one family
per input: byte flips, truncations, inserted or deleted byte runs, splices of two seeds, and
format-aware field edits (`fields`: .apca HEAD values and chunk payloads re-framed with valid
CRCs, .npy headers and members re-zipped, PC2/MDD header integers, OBJ/XYZ/PLY/USDA tokens and
lines, per-frame OBJ folders that lose, gain or rename frames, small crafted decompression bombs).

Each reader runs in its own worker subprocess (`Worker`): it imports the readers, runs every seed
once, then caps its address space with RLIMIT_AS at its size then plus --rss-cap-mb, so a
decompression bomb raises MemoryError there instead of taking the machine. A hang is killed and
the worker restarted. The first input of each distinct crash (exception type and raising line)
is saved under benchmarks/out/fuzz/<reader>/<n>/ with its traceback. One table is printed:
executions, accepted and rejected inputs, crashes, distinct crashes, hangs, peak RSS of the
worker and its rise over the start. tests/test_fuzz.py runs the same readers and mutations
briefly under hypothesis.
"""

from __future__ import annotations

import argparse
import dataclasses
import io
import json
import math
import os
import pathlib
import pickle
import random
import resource
import select
import shutil
import signal
import struct
import sys
import tempfile
import time
import traceback
import warnings
import zipfile
from collections.abc import Callable

ROOT = pathlib.Path(__file__).resolve().parents[1]
if __name__ == "__main__":
    sys.path[:0] = [str(ROOT), str(ROOT / "codec")]

import numpy as np  # noqa: E402

Input = dict[str, bytes]  # relative file name -> content
FAMILIES = ("flip", "truncate", "runs", "splice", "fields")


# -- the readers and their contract (run inside the worker) ----------------------------------


class ContractViolation(AssertionError):
    """A reader returned a result that breaks its documented contract."""


def _check(ok: bool, what: str) -> None:
    if not ok:
        raise ContractViolation(what)


def _check_faces(faces, n: int, where: str) -> None:
    if faces is None:
        return
    _check(isinstance(faces, np.ndarray), f"{where}: faces is a {type(faces).__name__}")
    _check(faces.dtype == np.int32, f"{where}: faces dtype {faces.dtype}, expected int32")
    _check(faces.ndim == 2 and faces.shape[1] == 3, f"{where}: faces shape {faces.shape}")
    if faces.size:
        lo, hi = int(faces.min()), int(faces.max())
        _check(lo >= 0 and hi < n, f"{where}: face indices [{lo}, {hi}] outside [0, {n})")


def _check_frames(frames, faces, where: str) -> None:
    _check(isinstance(frames, np.ndarray), f"{where}: frames is a {type(frames).__name__}")
    _check(frames.dtype == np.float32, f"{where}: frames dtype {frames.dtype}, expected float32")
    _check(frames.ndim == 3 and frames.shape[2] == 3, f"{where}: frames shape {frames.shape}")
    _check(frames.shape[0] >= 1 and frames.shape[1] >= 1, f"{where}: empty {frames.shape}")
    _check(bool(np.isfinite(frames).all()), f"{where}: NaN/Inf in frames {frames.shape}")
    _check_faces(faces, frames.shape[1], where)


def _read_record(record) -> None:
    import apca

    frames = apca.decode_frames(record)
    _check(
        frames.shape[:2] == (record.n_frames, record.n_vertices),
        f"decode_frames: shape {frames.shape}, record says {record.n_frames} x {record.n_vertices}",
    )
    _check_frames(frames, record.faces, "decode_frames")


def _decode(folder: pathlib.Path, name: str) -> None:
    import apca

    _read_record(apca.decode((folder / name).read_bytes()))


def _read(folder: pathlib.Path, name: str) -> None:
    import apca

    _read_record(apca.read(folder / name))


def _animation(folder: pathlib.Path, name: str) -> None:
    import apca

    anim = apca.read_animation(folder / name)
    _check_frames(anim.frames, anim.faces, "read_animation")
    _check(anim.fps is None or (math.isfinite(anim.fps) and anim.fps > 0), f"fps {anim.fps}")


def _usd(folder: pathlib.Path, name: str) -> None:
    import apca

    anim = apca.read_usd_animation(folder / name)
    _check_frames(anim.frames, anim.faces, "read_usd_animation")
    _check(anim.fps is None or (math.isfinite(anim.fps) and anim.fps > 0), f"fps {anim.fps}")


def _points(folder: pathlib.Path, name: str) -> None:
    import jaxsimp

    data = jaxsimp.read_points(folder / name)
    p = data.points
    _check(isinstance(p, np.ndarray) and p.dtype == np.float32, f"points dtype {p.dtype}")
    _check(p.ndim == 2 and p.shape[1] == 3, f"points shape {p.shape}")
    if data.normals is not None:
        n = data.normals
        _check(n.dtype == np.float32 and n.shape == p.shape, f"normals {n.dtype} {n.shape}")
    _check_faces(data.faces, p.shape[0], "read_points")


# -- seeds -------------------------------------------------------------------------------------


def make_seeds(folder: pathlib.Path) -> dict[str, list[Input]]:
    """Small valid inputs of every target, written by the project's own writers into `folder`."""
    import apca
    import jaxsimp

    folder.mkdir(parents=True, exist_ok=True)
    vectors = sorted((ROOT / "spec" / "vectors").glob("*.apca"))
    by_codec: dict[int, list[Input]] = {1: [], 2: [], 3: []}
    for f in vectors:
        by_codec[apca.info(f.read_bytes())["entropy"]].append({"in.apca": f.read_bytes()})
    record = apca.read(ROOT / "spec" / "vectors" / "tiny.apca")
    frames = apca.decode_frames(record)[:3]
    faces = record.faces if record.faces is not None else np.array([[0, 1, 2]], np.int32)

    def written(name: str, write: Callable[[pathlib.Path], None]) -> Input:
        path = folder / name
        write(path)
        if path.is_dir():
            return {f"{name}/{f.name}": f.read_bytes() for f in sorted(path.iterdir())}
        return {name: path.read_bytes()}

    def anim(name: str, **kw) -> Input:
        return written(name, lambda p: apca.write_animation(p, frames, **kw))

    seeds = {
        "apca-c1": by_codec[1],
        "apca-c2": by_codec[2],
        "apca-c3": by_codec[3],
        "apca-read": [{"in.apca": s["in.apca"]} for c in (1, 2, 3) for s in by_codec[c][:1]],
        "anim-npz": [
            {"in.npz": anim("a.npz", faces=faces, fps=30.0)["a.npz"]},
            {"in.npz": anim("b.npz")["b.npz"]},
        ],
        "anim-pc2": [{"in.pc2": anim("a.pc2")["a.pc2"]}],
        "anim-mdd": [{"in.mdd": anim("a.mdd", fps=25.0)["a.mdd"]}],
        "anim-obj-folder": [
            {k.replace("seq/", "in/"): v for k, v in anim("seq", faces=faces).items()}
        ],
    }
    seeds["anim-obj-file"] = [{"in.obj": v} for v in list(seeds["anim-obj-folder"][0].values())[:2]]
    usd_record = apca.read(ROOT / "spec" / "vectors" / "rd_mesh.apca")
    for kind in ("usda", "usdc"):
        seeds[f"usd-{kind}"] = [
            {f"in.{kind}": written(f"a.{kind}", lambda p: apca.to_usd(usd_record, p))[f"a.{kind}"]}
        ]
    points = frames[0]
    normals = np.tile(np.float32([[0.0, 0.0, 1.0]]), (len(points), 1))

    def pts(name: str, **kw) -> bytes:
        return written(name, lambda p: jaxsimp.write_points(p, points, **kw))[name]

    ascii_ply = (
        f"ply\nformat ascii 1.0\ncomment fuzz seed\nelement vertex {len(points)}\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n"
        + "".join(f"{x:.9g} {y:.9g} {z:.9g} 0 0 1\n" for x, y, z in points)
        + "".join(f"3 {a} {b} {c}\n" for a, b, c in faces)
    ).encode()
    seeds |= {
        "points-ply-ascii": [{"in.ply": ascii_ply}],
        "points-ply-binary": [
            {"in.ply": pts("a.ply", normals=normals, faces=faces)},
            {"in.ply": pts("b.ply")},
        ],
        "points-obj": [
            {"in.obj": pts("a.obj", normals=normals, faces=faces)},
            {"in.obj": pts("b.obj")},
        ],
        "points-xyz": [{"in.xyz": pts("a.xyz", normals=normals)}, {"in.xyz": pts("b.xyz")}],
        "points-npz": [
            {"in.npz": pts("a.npz", normals=normals, faces=faces)},
            {"in.npz": pts("b.npz")},
        ],
    }
    return seeds


# -- mutations ---------------------------------------------------------------------------------

_INTS = (0, 1, -1, 2, 3, 4, 7, 8, 63, 64, 127, 128, 255, 256, 4095, 4096, 4097, 65535, 65536)
_INTS += (2**16 + 1, 2**24, 2**24 + 1, 2**26, 2**27, 2**31 - 1, 2**31, 2**32 - 1, 2**32)
_INTS += (-(2**31), 2**63 - 1, -(2**63))
_FLOATS = (0.0, -0.0, math.nan, math.inf, -math.inf, 1e-300, 1e300, 5e-324, 1.0, -1.0, 3.4e38)
_BYTES = (0x00, 0x01, 0x7F, 0x80, 0xFF, 0x20, 0x0A, 0x2D, 0x2E, 0x30, 0x39)


def _flip(rnd: random.Random, data: bytes) -> bytes:
    """Flip 1-8 bits or overwrite 1-4 bytes with interesting values."""
    if not data:
        return bytes([rnd.choice(_BYTES)])
    out = bytearray(data)
    for _ in range(rnd.randint(1, 8) if rnd.random() < 0.5 else 1):
        i = rnd.randrange(len(out))
        if rnd.random() < 0.6:
            out[i] ^= 1 << rnd.randrange(8)
        else:
            out[i] = rnd.choice(_BYTES)
    return bytes(out)


def _truncate(rnd: random.Random, data: bytes) -> bytes:
    """Keep a prefix (any length below the whole), sometimes cut from the front instead."""
    if not data:
        return data
    n = rnd.randrange(len(data))
    if rnd.random() < 0.5:  # near the end: a file cut short while being written
        n = max(0, len(data) - 1 - rnd.randrange(min(len(data), 64)))
    return data[n:] if rnd.random() < 0.1 else data[:n]


def _runs(rnd: random.Random, data: bytes) -> bytes:
    """Insert, delete or duplicate a run of 1-64 bytes (rarely up to 64 KiB)."""
    n = rnd.randint(1, 64) if rnd.random() < 0.9 else rnd.randint(65, 1 << 16)
    i = rnd.randint(0, len(data))
    op = rnd.choice(("insert", "delete", "duplicate"))
    if op == "delete" and data:
        return data[:i] + data[i + n :]
    if op == "duplicate" and data:
        i = rnd.randrange(len(data))
        return data[: i + n] + data[i : i + n] + data[i + n :]
    fill = (
        bytes(rnd.getrandbits(8) for _ in range(min(n, 256))) * (n // 256 + 1)
        if rnd.random() < 0.5
        else bytes([rnd.choice(_BYTES)]) * n
    )
    return data[:i] + fill[:n] + data[i:]


def _splice(rnd: random.Random, data: bytes, other: bytes) -> bytes:
    """The head of one seed followed by the tail of another."""
    i, j = rnd.randint(0, len(data)), rnd.randint(0, len(other))
    return data[:i] + other[j:]


def _interesting(rnd: random.Random, old, depth: int = 0):
    """A replacement for one decoded header value: near it, at a limit, or of another type."""
    if rnd.random() < 0.1 or depth > 3:
        return rnd.choice((None, "x", [], {}, 1.5, True, -1, 2**40, "F" * 300))
    if isinstance(old, bool):
        return rnd.choice((not old, 0, 1, None))
    if isinstance(old, int):
        return rnd.choice((old + 1, old - 1, old * 2, old * 1000, -old, rnd.choice(_INTS)))
    if isinstance(old, float):
        return rnd.choice((rnd.choice(_FLOATS), old * 1e6, old / 1e6, -old, int(old), old * 2))
    if isinstance(old, list):
        if old and rnd.random() < 0.7:
            out = list(old)
            i = rnd.randrange(len(out))
            out[i] = _interesting(rnd, out[i], depth + 1)
            return out
        return rnd.choice((old[:-1], old + [old[-1] if old else 0], [], old * 30))
    if isinstance(old, dict):
        out = dict(old)
        if out and rnd.random() < 0.8:
            key = rnd.choice(list(out))
            if rnd.random() < 0.15:
                del out[key]
            else:
                out[key] = _interesting(rnd, out[key], depth + 1)
        else:
            out[rnd.choice(("extra", "F", "mean", 7))] = rnd.choice((1, 1.0, "x"))
        return out
    return rnd.choice((0, 1.0, "x", None))


def _byte_mutation(rnd: random.Random, data: bytes) -> bytes:
    return rnd.choice((_flip, _truncate, _runs))(rnd, data)


def _zeros_stream(count: int) -> bytes:
    """Codec-1 payload of `count` zero values (zstd of 4·count zero bytes: tiny on disk)."""
    import zstandard

    return zstandard.ZstdCompressor(level=1, write_content_size=True).compress(bytes(4 * count))


def _apca_fields(rnd: random.Random, data: bytes, other: bytes) -> bytes:
    """Re-framed .apca edits (valid CRCs): HEAD values, chunk payloads and list, version,
    and for codec 1 a bomb (big F, V or T with all-zero streams that zstd shrinks to bytes)."""
    import msgpack

    from apca import ApcaError, _container
    from apca._container import Chunk

    try:
        minor, chunks = _container.unpack(data)
        head_at = next(i for i, c in enumerate(chunks) if c.type == _container.HEAD)
        head = msgpack.unpackb(chunks[head_at].payload)
    except (ApcaError, StopIteration, ValueError, msgpack.UnpackException):
        return _flip(rnd, data)
    op = rnd.choice(("head", "head", "head", "payload", "payload", "chunks", "minor"))
    if op == "head":
        for _ in range(rnd.choice((1, 1, 1, 2, 3))):
            key = rnd.choice(list(head))
            head[key] = _interesting(rnd, head[key])
        chunks[head_at] = Chunk(_container.HEAD, msgpack.packb(head, use_bin_type=True))
    elif op == "payload":
        i = rnd.randrange(len(chunks))
        chunks[i] = Chunk(
            chunks[i].type, _byte_mutation(rnd, chunks[i].payload), chunks[i].required
        )
    elif op == "chunks":
        i = rnd.randrange(len(chunks))
        how = rnd.choice(("drop", "duplicate", "swap", "required", "retype", "foreign"))
        c = chunks[i]
        if how == "drop":
            del chunks[i]
        elif how == "duplicate":
            chunks.insert(rnd.randint(0, len(chunks)), c)
        elif how == "swap":
            j = rnd.randrange(len(chunks))
            chunks[i], chunks[j] = chunks[j], chunks[i]
        elif how == "required":
            chunks[i] = Chunk(c.type, c.payload, not c.required)
        elif how == "retype":
            chunks[i] = Chunk(rnd.choice((0, 1, 2, 3, 4, 5, 6, 7, 8, 255)), c.payload, c.required)
        else:
            try:
                _, theirs = _container.unpack(other)
            except ApcaError:
                theirs = []
            same = [t for t in theirs if t.type == c.type]
            if same:
                chunks[i] = rnd.choice(same)
    else:
        minor = rnd.choice((0, 1, 2, 3, 255))
    try:
        return _container.pack(chunks, minor=minor)
    except (ApcaError, ValueError, TypeError):
        return data


def _apca_bomb(rnd: random.Random, data: bytes, other: bytes) -> bytes:
    """A valid codec-1 file of a few KiB whose F and V promise 2 GiB to 16 TiB of frames: HEAD
    scaled up, every stream all zeros (16 M values at most, which zstd stores in bytes)."""
    import msgpack

    from apca import _container
    from apca._container import Chunk

    minor, chunks = _container.unpack(data)
    head = msgpack.unpackb(chunks[0].payload)
    cap = 1 << 24  # values per stream
    ks = sum(head["k"])
    F = min(rnd.choice((1 << 12, 1 << 16, 1 << 20)), cap // max(ks, 12))
    V = min(rnd.choice((1 << 12, 1 << 16, 1 << 20)), cap // max(ks, 3))
    T = head["T"] * rnd.choice((1, 1, 1000))
    head = dict(head, F=F, V=V, T=T)
    counts = {
        _container.MEAN: 3 * V,
        _container.BASES: ks * V,
        _container.COEFFS: F * ks,
        _container.AFFINE: 12 * F,
        _container.FACES: 3 * T,
    }
    out = [Chunk(_container.HEAD, msgpack.packb(head, use_bin_type=True))]
    out += [
        Chunk(c.type, _zeros_stream(counts[c.type]), c.required) if c.type in counts else c
        for c in chunks[1:]
    ]
    return _container.pack(out, minor=minor)


_DESCRS = (
    "<f4", "<f8", ">f4", "<f2", "<i4", "<i8", "|u1", "|b1", "<c8", "|O", "<U4", "|S4", "|V12",
    "<M8[s]", "<m8[s]", "f4", "x",
)  # fmt: skip


def _npy_read_header(fp: io.BytesIO, version: tuple[int, int]):
    fmt = np.lib.format
    if version == (1, 0):
        return fmt.read_array_header_1_0(fp)
    if version == (2, 0):
        return fmt.read_array_header_2_0(fp)
    raise ValueError(f"npy version {version}")


def _npy_header(rnd: random.Random, member: bytes) -> bytes:
    """A .npy member with an edited header (shape, dtype or fortran_order; maybe unparsable),
    its data kept."""
    fmt = np.lib.format
    try:
        fp = io.BytesIO(member)
        version = fmt.read_magic(fp)
        shape, fortran, dtype = _npy_read_header(fp, version)
        data = member[fp.tell() :]
    except (ValueError, OSError):
        return _flip(rnd, member)
    descr = repr(fmt.dtype_to_descr(dtype))
    shape_text, fortran_text = repr(tuple(shape)), repr(fortran)
    what = rnd.choice(("shape", "shape", "dtype", "fortran", "garbage"))
    if what == "shape":
        dims = list(shape)
        how = rnd.choice(("edit", "edit", "drop", "add"))
        if how == "edit" and dims:
            i = rnd.randrange(len(dims))
            dims[i] = rnd.choice((0, 1, 2, 3, 4, -1, dims[i] + 1, dims[i] - 1, 2**31, 2**40, 10**6))
        elif how == "drop" and dims:
            dims.pop(rnd.randrange(len(dims)))
        else:
            dims.insert(rnd.randint(0, len(dims)), rnd.choice((0, 1, 3)))
        shape_text = repr(tuple(dims))
    elif what == "dtype":
        descr = repr(rnd.choice(_DESCRS))
        if rnd.random() < 0.2:
            descr = "[('x', '<f4'), ('y', '<f4'), ('z', '<f4')]"
    elif what == "fortran":
        fortran_text = rnd.choice(("True", "False", "1", "'no'", "None"))
    header = f"{{'descr': {descr}, 'fortran_order': {fortran_text}, 'shape': {shape_text}, }}"
    if what == "garbage":
        header = rnd.choice(
            (
                header[: rnd.randrange(len(header))],
                "{'descr': '<f4', 'shape': (1, 1, 3)}",
                "{}",
                "[1, 2]",
                "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 1, 3), 'x': __import__}",
                "{'descr': '<f4', 'fortran_order': False, 'shape': (1.5, 1, 3), }",
            )
        )
    text = header.encode("latin1")
    big = rnd.random() < 0.2
    pad = -(len(text) + 1 + (12 if big else 10)) % 64
    text += b" " * pad + b"\n"
    prefix = fmt.magic(2 if big else 1, 0) + struct.pack("<I" if big else "<H", len(text))
    return prefix + text + data


def _npz_fields(rnd: random.Random, data: bytes, other: bytes) -> bytes:
    """Edits inside the zip members of an .npz (.npy headers, member bytes, member list), then
    re-zipped; or a zip that lies about a member's size (a bomb without the bytes)."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            members = [(i.filename, zf.read(i)) for i in zf.infolist()]
    except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, RuntimeError):
        return _flip(rnd, data)
    except Exception:  # zipfile can raise almost anything on damaged input; mutate the bytes
        return _flip(rnd, data)
    op = rnd.choice(("header", "header", "header", "member", "list"))
    if op in ("header", "member") and members:
        i = rnd.randrange(len(members))
        name, body = members[i]
        body = _npy_header(rnd, body) if op == "header" else _byte_mutation(rnd, body)
        members[i] = (name, body)
    elif op == "list":
        how = rnd.choice(("drop", "duplicate", "rename", "add"))
        if how == "drop" and members:
            members.pop(rnd.randrange(len(members)))
        elif how == "duplicate" and members:
            members.append(rnd.choice(members))
        elif how == "rename" and members:
            i = rnd.randrange(len(members))
            members[i] = (
                rnd.choice(("faces.npy", "fps.npy", "x.npy", "points", "v.npy")),
                members[i][1],
            )
        else:
            array = rnd.choice(
                (
                    np.float64(-3.0),
                    np.zeros((2, 3), np.int64),
                    np.array(["a"]),
                    np.float32(math.nan),
                )
            )
            buf = io.BytesIO()
            np.save(buf, array)
            members.append((rnd.choice(("fps.npy", "faces.npy", "normals.npy")), buf.getvalue()))
    out = io.BytesIO()
    method = rnd.choice((zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED))
    with zipfile.ZipFile(out, "w", method) as zf, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # duplicate member names are one of the mutations
        for name, body in members:
            zf.writestr(name, body)
    return out.getvalue()


def _npz_bomb(rnd: random.Random, data: bytes, other: bytes) -> bytes:
    """An .npz whose first array claims a shape of 4 MiB to 4 GiB, with the zip directory's
    uncompressed size agreeing (the data is absent: the CRC check would fail at the end)."""
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        members = [(i.filename, zf.read(i)) for i in zf.infolist()]
    members.sort(key=lambda m: m[0] not in ("vertices.npy", "points.npy"))
    name, body = members[0]
    fp = io.BytesIO(body)
    fmt = np.lib.format
    try:
        shape, fortran, dtype = _npy_read_header(fp, fmt.read_magic(fp))
    except ValueError:
        return body
    values = rnd.choice((1 << 20, 1 << 27, 1 << 29, 1 << 29))  # float32: 4 MiB to 2 GiB
    frames = values // max(1, int(np.prod(shape[1:])))
    shape = (frames, *shape[1:]) if len(shape) > 1 else (frames,)
    buf = io.BytesIO()
    descr = fmt.dtype_to_descr(dtype)
    fmt.write_array_header_1_0(buf, {"descr": descr, "fortran_order": False, "shape": shape})
    head = buf.getvalue()
    size = len(head) + int(np.prod(shape)) * dtype.itemsize
    if size >= 1 << 32:
        return body
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr(name, head + bytes(64))
        for other_name, other_body in members[1:]:
            zf.writestr(other_name, other_body)
    raw = bytearray(out.getvalue())
    # Patch the sizes of the first member: local header (offset 18, 22) and central directory.
    struct.pack_into("<II", raw, 18, size, size)
    cd = raw.find(b"PK\x01\x02")
    if cd >= 0:
        struct.pack_into("<II", raw, cd + 20, size, size)
    return bytes(raw)


def _int_fields(offsets: tuple[int, ...], endian: str) -> Callable:
    """Overwrite one 32-bit header field (int or float) of a binary cache file."""

    def mutate(rnd: random.Random, data: bytes, other: bytes) -> bytes:
        out = bytearray(data)
        at = rnd.choice(offsets)
        if rnd.random() < 0.2:
            at = 4 * rnd.randrange(max(1, len(data) // 4))
        if at + 4 > len(out):
            return _flip(rnd, data)
        if rnd.random() < 0.7:
            old = struct.unpack_from(endian + "i", out, at)[0]
            value = rnd.choice((old + 1, old - 1, old * 2, rnd.choice(_INTS)))
            struct.pack_into(endian + "I", out, at, value % 2**32)
        else:
            value = rnd.choice((0.0, -0.0, math.nan, math.inf, -math.inf, 1e-45, 3.4e38, -1.0))
            struct.pack_into(endian + "f", out, at, value)
        return bytes(out)

    return mutate


_TOKENS = (
    b"nan", b"inf", b"-inf", b"1e400", b"-1e39", b"1e39", b"0", b"-0", b"-1", b"1", b"2", b"3",
    b"4294967296", b"99999999999999999999", b"-9223372036854775809", b"1/1/1", b"1//1", b"//",
    b"/", b"0x1f", b"1.5e", b"..", b"+", b"-", b"e", b"\x00", b"\xff\xfe", "\u00e9".encode(),
    b"\\", b'"', b"'", b"[", b"]", b"{", b"}", b"(", b")", b",", b"=", b"#", b"\t", b"\r", b"",
)  # fmt: skip
_LINES = {
    "obj": (
        b"v 1 2 3", b"v 1 2", b"v nan 0 0", b"v 1e39 0 0", b"vn 0 0 1", b"vn 1", b"f 1 2 3",
        b"f 1 2", b"f 0 1 2", b"f -1 -2 -3", b"f -99 1 2", b"f 1/2/3 2/3/4 3/4/5",
        b"f 1//1 2//2 3//3", b"f 1 2 3 4 5 6", b"f 99999999999 1 2", b"vt 0 0", b"o x", b"g",
        b"usemtl m", b"mtllib x.mtl", b"l 1 2", b"f", b"v", b"# c", b"\\", b"f 1 1 1",
    ),
    "xyz": (
        b"1 2 3", b"1 2 3 4 5 6", b"1 2", b"1 2 3 4", b"nan nan nan", b"1e39 0 0", b"# c", b"",
        b"a b c", b"1,2,3", b"1 2 3 # c",
    ),
    "ply": (
        b"element vertex 0", b"element vertex 4294967295", b"element vertex -1",
        b"element vertex 100000000", b"element face 1000000", b"element face -5",
        b"property float x", b"property double nx", b"property list uchar int vertex_indices",
        b"property list int int vertex_indices", b"property list uchar float vertex_indices",
        b"property list uint uint vertex_indices", b"property char x", b"property int128 x",
        b"format binary_little_endian 1.0", b"format binary_big_endian 1.0", b"format ascii 1.0",
        b"format ascii 2.0", b"comment x", b"obj_info y", b"end_header", b"ply", b"element foo 3",
        b"property float", b"element", b"1 2 3", b"3 0 1 2", b"255 0 1", b"3 0 1 99",
        b"3 -1 0 1", b"nan 0 0 0 0 1",
    ),
    "usda": (
        b"point3f[] points = [(0, 0, 0), (1, 0, 0)]",
        b"int[] faceVertexIndices = [0, 1, 999999]",
        b"int[] faceVertexIndices = [-1, 0, 1]",
        b"int[] faceVertexCounts = [3, 2]",
        b"int[] faceVertexCounts = [1000000000]",
        b"timeCodesPerSecond = 0",
        b"timeCodesPerSecond = -24",
        b"endTimeCode = 1e9",
        b"endTimeCode = 100000",
        b"startTimeCode = -1e9",
        b"float3[] extent = []",
        b'uniform token orientation = "leftHanded"',
        b'def Mesh "M2" {}',
        b'def Points "P" { point3f[] points = [(0, 0, 0)] }',
        b"}", b"{", b"(", b")", b"[", b"]",
        b"matrix4d xformOp:transform = ( (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0), (0, 0, 0, 0) )",
        b"prepend references = @missing.usda@",
        b"subLayers = [@missing.usda@]",
        b"float[] blendShapeWeights.timeSamples = { 0: [1e39], 1: [nan] }",
        b"int[] primvars:skel:jointIndices = [99, -1]",
        b'uniform token[] joints = ["a", "a/b", "a/b/c"]',
        b"#usda 2.0",
    ),
}  # fmt: skip


def _text_fields(kind: str) -> Callable:
    """Token and line edits of a text format (OBJ, XYZ, ASCII PLY, USDA)."""
    lines_dict = _LINES[kind]

    def mutate(rnd: random.Random, data: bytes, other: bytes) -> bytes:
        lines = data.split(b"\n")
        i = rnd.randrange(len(lines))
        op = rnd.choice(("token", "token", "line", "insert", "duplicate", "delete", "repeat"))
        if op == "token":
            words = lines[i].split(b" ")
            j = rnd.randrange(len(words))
            new = rnd.choice(_TOKENS)
            if rnd.random() < 0.5:
                words[j] = new
            else:
                words.insert(j, new)
            lines[i] = b" ".join(words)
        elif op == "line":
            lines[i] = rnd.choice(lines_dict)
        elif op == "insert":
            lines.insert(i, rnd.choice(lines_dict))
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "delete":
            del lines[i]
        else:
            lines[i : i + 1] = [lines[i]] * rnd.choice((10, 1000, 20000))
        return b"\n".join(lines)

    return mutate


def _ply_binary_fields(rnd: random.Random, data: bytes, other: bytes) -> bytes:
    """Edits of a binary PLY: its text header (lines, counts, types), or an int in the body."""
    at = data.find(b"end_header\n")
    if at < 0:
        return _flip(rnd, data)
    header, body = data[:at], data[at:]
    if rnd.random() < 0.75:
        return _text_fields("ply")(rnd, header, other) + body
    return header + _int_fields((11, 15, 19), "<")(rnd, body, other)


def _usdc_fields(rnd: random.Random, data: bytes, other: bytes) -> bytes:
    """An interesting 32- or 64-bit integer written over an aligned word of a USD crate file
    (the bootstrap's table-of-contents offset at byte 16, the sections, counts and offsets)."""
    out = bytearray(data)
    at = 16 if rnd.random() < 0.2 else 8 * rnd.randrange(max(1, len(data) // 8))
    if at + 8 > len(out):
        return _flip(rnd, data)
    old = struct.unpack_from("<q", out, at)[0]
    value = rnd.choice((old + 1, old - 1, old * 2, old + 8, rnd.choice(_INTS), len(data)))
    if rnd.random() < 0.5:
        struct.pack_into("<Q", out, at, value % 2**64)
    else:
        struct.pack_into("<I", out, at + 4 * rnd.randrange(2), value % 2**32)
    return bytes(out)


def _obj_folder_fields(rnd: random.Random, inp: Input) -> Input:
    """Per-frame OBJ folders that lose, gain, rename or alter frames."""
    out = dict(inp)
    names = sorted(out)
    folder = names[0].split("/")[0]
    name = rnd.choice(names)
    op = rnd.choice(("drop", "add", "rename", "text", "foreign", "vertices"))
    if op == "drop" and len(out) > 1:
        del out[name]
    elif op == "add":
        new = rnd.choice(("frame_9.obj", "frame_0001.OBJ", "frame_01.obj", "x.obj", "9999.obj"))
        out[f"{folder}/{new}"] = out[name]
    elif op == "rename":
        new = rnd.choice(("frame.obj", "frame_1.obj", "a1b2.obj", "1.txt", "frame_00.obj"))
        out[f"{folder}/{new}"] = out.pop(name)
    elif op == "foreign":
        out[f"{folder}/{rnd.choice(('notes.txt', 'sub/1.obj', '.obj'))}"] = b"v 1 2 3\n"
    elif op == "vertices":
        out[name] = out[name] + b"\nv 0 0 0\n"
    else:
        out[name] = _text_fields("obj")(rnd, out[name], b"")
    return out


@dataclasses.dataclass(frozen=True)
class Target:
    """One reader: what it calls, the file (or folder) of the input it reads, its field edits."""

    name: str
    read: Callable[[pathlib.Path, str], None]
    path: str
    fields: Callable[[random.Random, bytes, bytes], bytes]
    ci_examples: int = 40  # hypothesis examples per family in tests/test_fuzz.py
    bomb: Callable[[random.Random, bytes, bytes], bytes] | None = None  # small file, huge claim

    @property
    def families(self) -> tuple[str, ...]:
        return FAMILIES + (("bomb",) if self.bomb else ())


TARGETS = {
    t.name: t
    for t in (
        Target("apca-c1", _decode, "in.apca", _apca_fields, 40, _apca_bomb),
        Target("apca-c2", _decode, "in.apca", _apca_fields, 40),
        Target("apca-c3", _decode, "in.apca", _apca_fields, 40),
        Target("apca-read", _read, "in.apca", _apca_fields, 10),
        Target("anim-npz", _animation, "in.npz", _npz_fields, 30, _npz_bomb),
        Target("anim-pc2", _animation, "in.pc2", _int_fields((12, 16, 20, 24, 28), "<"), 20),
        Target("anim-mdd", _animation, "in.mdd", _int_fields((0, 4, 8, 12, 16), ">"), 20),
        Target("anim-obj-file", _animation, "in.obj", _text_fields("obj"), 30),
        Target("anim-obj-folder", _animation, "in", _text_fields("obj"), 20),
        Target("usd-usda", _usd, "in.usda", _text_fields("usda"), 10),
        Target("usd-usdc", _usd, "in.usdc", _usdc_fields, 25),
        Target("points-ply-ascii", _points, "in.ply", _text_fields("ply"), 20),
        Target("points-ply-binary", _points, "in.ply", _ply_binary_fields, 20),
        Target("points-obj", _points, "in.obj", _text_fields("obj"), 20),
        Target("points-xyz", _points, "in.xyz", _text_fields("xyz"), 20),
        Target("points-npz", _points, "in.npz", _npz_fields, 20, _npz_bomb),
    )
}


def _selftest_bomb(folder: pathlib.Path, name: str) -> None:
    np.ones(int((folder / name).read_bytes()) << 20, np.uint8)  # that many MiB, touched


def _selftest_hang(folder: pathlib.Path, name: str) -> None:
    time.sleep(3600)


def _selftest_crash(folder: pathlib.Path, name: str) -> None:
    struct.unpack("<I", (folder / name).read_bytes())


def _selftest_reject(folder: pathlib.Path, name: str) -> None:
    from jaxsimp import PointFileError

    raise PointFileError(f"{folder / name}: rejected")


def _selftest_abort(folder: pathlib.Path, name: str) -> None:
    os.abort()


# Readers that misbehave on purpose: tests/test_fuzz.py checks that the worker reports each.
SELFTESTS = {
    f"selftest-{what}": Target(f"selftest-{what}", read, "in.bin", _flip)
    for what, read in (
        ("bomb", _selftest_bomb),
        ("hang", _selftest_hang),
        ("crash", _selftest_crash),
        ("reject", _selftest_reject),
        ("abort", _selftest_abort),
    )
}


def mutate(target: str, family: str, rnd: random.Random, seed: Input, other: Input) -> Input:
    """One mutated input of `target` from `seed` (`other`: a second seed, for splices)."""
    t = TARGETS[target]
    out = dict(seed)
    if t.path in ("in",) and family == "fields" and rnd.random() < 0.5:
        return _obj_folder_fields(rnd, out)
    name = rnd.choice(sorted(out))
    data, theirs = out[name], rnd.choice(list(other.values()))
    if family == "flip":
        out[name] = _flip(rnd, data)
    elif family == "truncate":
        out[name] = _truncate(rnd, data)
    elif family == "runs":
        out[name] = _runs(rnd, data)
    elif family == "splice":
        out[name] = _splice(rnd, data, theirs)
    elif family == "bomb":
        out[name] = t.bomb(rnd, data, theirs)
    else:
        out[name] = t.fields(rnd, data, theirs)
    return out


# -- the worker: runs inputs under an address-space cap, in a subprocess ------------------------


def _vm_kib(field: str) -> int:
    for line in pathlib.Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def _run_one(target: str, files: Input, scratch: pathlib.Path) -> dict:
    from jaxsimp import JaxsimpError

    folder = pathlib.Path(tempfile.mkdtemp(dir=scratch))
    try:
        for name, body in files.items():
            path = folder / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(body)
        t = TARGETS.get(target) or SELFTESTS[target]
        t0 = time.perf_counter()
        try:
            t.read(folder, t.path)
        except JaxsimpError as err:
            kind, detail, where = "rejected", f"{type(err).__name__}: {err}", ""
        except Exception as err:  # the contract: nothing else may escape a reader
            kind, detail, where = "crash", "".join(traceback.format_exception(err)), _where(err)
        else:
            kind, detail, where = "ok", "", ""
        seconds = time.perf_counter() - t0
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    # The peak RSS since the child started (its VmHWM, what getrusage's ru_maxrss reports).
    rss = _vm_kib("VmHWM")
    return {"kind": kind, "detail": detail, "where": where, "seconds": seconds, "maxrss_kib": rss}


def _where(err: Exception) -> str:
    """'ExceptionType at file:line in function', the innermost frame in the project's code
    outside this harness (or the innermost frame of all)."""
    frames = traceback.extract_tb(err.__traceback__)
    ours = [
        f
        for f in frames
        if f.filename.startswith(str(ROOT)) and not f.filename.endswith("benchmarks/fuzz.py")
    ]
    f = (ours or frames)[-1]
    name = "MemoryError" if isinstance(err, MemoryError) else type(err).__qualname__
    if isinstance(err, ContractViolation):
        name = f"ContractViolation ({err})"
    path = pathlib.Path(f.filename)
    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    return f"{name} at {shown}:{f.lineno} in {f.name}"


@dataclasses.dataclass
class Result:
    """What one input did: ok, rejected (a JaxsimpError), crash, or hang."""

    kind: str
    detail: str = ""
    where: str = ""
    seconds: float = 0.0
    maxrss_kib: int = 0

    @property
    def bad(self) -> bool:
        return self.kind in ("crash", "hang")

    def signature(self) -> str:
        """Exception type and the innermost line of project code (or the worker's fate)."""
        if self.where:
            return self.where
        return self.detail.splitlines()[0] if self.detail else self.kind


class Worker:
    """A forked child that runs inputs of the targets under an RLIMIT_AS cap.

    The warm-up inputs run first in this process, so that every import, compilation and lazy
    allocation (OpenBLAS buffers, numba caches, USD plugins) is done before the fork: the child
    then starts in milliseconds, caps its address space at its size plus `cap_mib`, resets its
    peak-RSS mark and serves (target, files) messages on a pipe. A child that hangs is killed
    and a fresh one forked.
    """

    def __init__(
        self,
        warmup: list[tuple[str, Input]],
        *,
        cap_mib: int = 1024,
        timeout_s: float = 5.0,
        stderr_path: pathlib.Path | None = None,
    ):
        self.cap_mib, self.timeout_s = cap_mib, timeout_s
        self.stderr_path = stderr_path or pathlib.Path(tempfile.gettempdir()) / "fuzz-worker.err"
        self.start_rss_kib = 0
        self.peak_rss_kib = 0
        self.restarts = -1
        self.pid = 0
        self._scratch = pathlib.Path(tempfile.mkdtemp(prefix="fuzz-"))
        # Seeds that already break the contract: (target, result); their mutants mostly will too.
        self.seed_failures = []
        for target, files in warmup:
            result = Result(**_run_one(target, files, self._scratch))
            if result.bad:
                self.seed_failures.append((target, result))
        self._start()

    def _start(self) -> None:
        self._stop()
        self.restarts += 1
        down_r, down_w = os.pipe()
        up_r, up_w = os.pipe()
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:  # the child: never returns into the caller (pytest, or main)
            code = 1
            try:
                os.close(down_w)
                os.close(up_r)
                _serve(down_r, up_w, self.cap_mib, self.stderr_path, self._scratch)
                code = 0
            finally:
                os._exit(code)
        os.close(down_r)
        os.close(up_w)
        self.pid, self._down, self._up = pid, down_w, up_r
        ready = self._receive(60.0)
        if not isinstance(ready, dict):
            raise RuntimeError(f"fuzz worker did not start: {self._stderr_tail()}")
        self.start_rss_kib = ready["rss_kib"]

    def _receive(self, timeout: float):
        """The next message, None after `timeout` seconds, "died" when the pipe closes."""
        deadline = time.monotonic() + timeout
        buf, need = b"", 8
        while len(buf) < need:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._up], [], [], left)[0]:
                return None
            chunk = os.read(self._up, need - len(buf))
            if not chunk:
                return "died"
            buf += chunk
            if need == 8 and len(buf) == 8:
                need = 8 + struct.unpack("<Q", buf)[0]
        return pickle.loads(buf[8:])

    def _stderr_tail(self) -> str:
        try:
            return self.stderr_path.read_bytes()[-3000:].decode(errors="replace")
        except OSError:
            return ""

    def run(self, target: str, files: Input) -> Result:
        """Run one input; a hang or a dead child is reported and a fresh child forked."""
        try:
            _write_message(self._down, (target, files))
            reply = self._receive(self.timeout_s)
        except BrokenPipeError:
            reply = "died"
        if isinstance(reply, dict):
            result = Result(**reply)
            self.peak_rss_kib = max(self.peak_rss_kib, result.maxrss_kib)
            return result
        if reply is None:
            result = Result("hang", f"no answer within {self.timeout_s:g} s", "hang")
        else:
            _, status = os.waitpid(self.pid, 0)
            self.pid = 0
            fate = (
                f"signal {signal.Signals(os.WTERMSIG(status)).name}"
                if os.WIFSIGNALED(status)
                else f"exit code {os.WEXITSTATUS(status)}"
            )
            result = Result("crash", f"worker died ({fate})\n{self._stderr_tail()}", fate)
        self._start()
        return result

    def _stop(self) -> None:
        if self.pid:
            os.close(self._down)
            os.close(self._up)
            try:
                os.kill(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.waitpid(self.pid, 0)
            self.pid = 0

    def close(self) -> None:
        self._stop()
        shutil.rmtree(self._scratch, ignore_errors=True)

    def __enter__(self) -> Worker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _write_message(fd: int, obj) -> None:
    body = pickle.dumps(obj)
    view = memoryview(struct.pack("<Q", len(body)) + body)
    while view:
        view = view[os.write(fd, view) :]


def _read_exactly(fd: int, n: int) -> bytes | None:
    buf = b""
    while len(buf) < n:
        chunk = os.read(fd, n - len(buf))
        if not chunk:
            return None
        buf += chunk
    return buf


def _serve(down: int, up: int, cap_mib: int, stderr_path: pathlib.Path, scratch) -> None:
    """The child's loop: cap the address space, then answer (target, files) messages."""
    import faulthandler

    err = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    os.dup2(err, 2)
    os.dup2(err, 1)  # stray prints of libraries go to the log, not to the caller's terminal
    faulthandler.enable(file=open(err, "w", closefd=False))  # a crash's stack, in the log
    vm_kib = _vm_kib("VmSize")
    resource.setrlimit(
        resource.RLIMIT_AS, ((vm_kib + cap_mib * 1024) * 1024, resource.RLIM_INFINITY)
    )
    pathlib.Path("/proc/self/clear_refs").write_text("5")  # peak RSS mark := current RSS
    _write_message(up, {"rss_kib": _vm_kib("VmHWM"), "vm_kib": vm_kib})
    while (head := _read_exactly(down, 8)) is not None:
        target, files = pickle.loads(_read_exactly(down, struct.unpack("<Q", head)[0]))
        _write_message(up, _run_one(target, files, scratch))


def save_input(folder: pathlib.Path, files: Input, result: Result) -> None:
    """Write a failing input (its files as the reader saw them) and its traceback."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, body in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(body)
    (folder / "traceback.txt").write_text(f"{result.kind}: {result.signature()}\n\n{result.detail}")


# -- the long run ------------------------------------------------------------------------------


def fuzz_target(
    name: str,
    seeds: list[Input],
    all_seeds: dict[str, list[Input]],
    *,
    seconds: float,
    rnd: random.Random,
    cap_mib: int,
    timeout_s: float,
    out: pathlib.Path,
) -> dict:
    """Mutate seeds of one target for `seconds`; count outcomes, save each distinct crash."""
    others = [s for ss in all_seeds.values() for s in ss]
    pool = list(seeds)  # seeds, then accepted mutants (bounded)
    counts = {"ok": 0, "rejected": 0, "crash": 0, "hang": 0}
    crashes: dict[str, str] = {}
    with Worker(
        [(name, s) for s in seeds], cap_mib=cap_mib, timeout_s=timeout_s,
        stderr_path=out.parent / f"{name}.worker.err",
    ) as worker:  # fmt: skip
        start = time.monotonic()
        while time.monotonic() - start < seconds:
            family = rnd.choice(TARGETS[name].families)
            if family == "bomb" and rnd.random() < 0.8:  # a bomb costs seconds: fewer of them
                family = rnd.choice(FAMILIES)
            seed = rnd.choice(pool if family != "bomb" else seeds)
            other = rnd.choice(seeds if rnd.random() < 0.7 else others)
            files = mutate(name, family, rnd, seed, other)
            result = worker.run(name, files)
            counts[result.kind] += 1
            if result.kind == "ok" and files != seed and len(pool) < 64:
                pool.append(files)
            if result.bad:
                sig = f"{family}: {result.signature()}"
                if sig not in crashes:
                    folder = out / f"{len(crashes) + 1:02d}"
                    save_input(folder, files, result)
                    crashes[sig] = str(folder.relative_to(ROOT))
        elapsed = time.monotonic() - start
        return {
            "target": name,
            "seconds": round(elapsed, 1),
            "executions": sum(counts.values()),
            "per_s": round(sum(counts.values()) / elapsed, 1),
            **counts,
            "distinct_crashes": len(crashes),
            "crash_files": crashes,
            "start_rss_mb": round(worker.start_rss_kib / 1024, 1),
            "peak_rss_mb": round(worker.peak_rss_kib / 1024, 1),
            "rise_mb": round((worker.peak_rss_kib - worker.start_rss_kib) / 1024, 1),
            "worker_restarts": worker.restarts,
        }


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=60.0, help="per reader, default 60")
    parser.add_argument("--seed", type=int, default=0, help="random seed, default 0")
    parser.add_argument(
        "--rss-cap-mb", type=int, default=1024, help="address space per worker over its start"
    )
    parser.add_argument("--timeout-s", type=float, default=5.0, help="per input, default 5")
    parser.add_argument("--targets", default=",".join(TARGETS), help="comma-separated readers")
    parser.add_argument("--json", help="write the table and crash list as JSON to this file")
    args = parser.parse_args()
    names = [n for n in args.targets.split(",") if n]
    unknown = sorted(set(names) - set(TARGETS))
    if unknown:
        parser.error(f"unknown --targets {unknown}; known: {', '.join(TARGETS)}")
    out = ROOT / "benchmarks" / "out" / "fuzz"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    with tempfile.TemporaryDirectory() as tmp:
        seeds = make_seeds(pathlib.Path(tmp))
    rows = []
    header = (
        f"{'reader':<18} {'seeds':>5} {'execs':>6} {'exec/s':>7} {'ok':>5} {'rejected':>8} "
        f"{'crashes':>7} {'distinct':>8} {'hangs':>5} {'start MB':>8} {'peak MB':>7} "
        f"{'rise MB':>7}"
    )
    print(header)
    print("-" * len(header))
    for name in names:
        row = fuzz_target(
            name,
            seeds[name],
            seeds,
            seconds=args.seconds,
            rnd=random.Random(f"{args.seed}-{name}"),
            cap_mib=args.rss_cap_mb,
            timeout_s=args.timeout_s,
            out=out / name,
        )
        rows.append(row)
        print(
            f"{name:<18} {len(seeds[name]):>5} {row['executions']:>6} {row['per_s']:>7.1f} "
            f"{row['ok']:>5} {row['rejected']:>8} {row['crash']:>7} {row['distinct_crashes']:>8} "
            f"{row['hang']:>5} {row['start_rss_mb']:>8.1f} {row['peak_rss_mb']:>7.1f} "
            f"{row['rise_mb']:>7.1f}",
            flush=True,
        )
    total = {k: sum(r[k] for r in rows) for k in ("executions", "crash", "hang")}
    print("-" * len(header))
    print(
        f"total: {total['executions']} executions, {total['crash']} crashes, {total['hang']} "
        f"hangs, peak RSS {max(r['peak_rss_mb'] for r in rows):.1f} MB (largest rise "
        f"{max(r['rise_mb'] for r in rows):.1f} MB, cap {args.rss_cap_mb} MB over the start)"
    )
    for r in rows:
        for sig, folder in r["crash_files"].items():
            print(f"  {r['target']}: {sig}\n    input and traceback: {folder}")
    if args.json:
        pathlib.Path(args.json).write_text(
            json.dumps({"args": vars(args), "rows": rows, "total": total}, indent=1)
        )


if __name__ == "__main__":
    main()
