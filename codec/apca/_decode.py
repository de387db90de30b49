"""The NumPy decoder: .apca bytes → `Record` → frames, with random access to frame ranges.

The decoder normalises everything once, at parse time (spec/apca.md §4): it checks the framing,
then the HEAD chunk's fields and ranges, then that no stream is promised more decoded bytes than
its payload may hold (§9), then decodes each known chunk into integer codes of exactly the shape
the header promises; unknown optional chunks are skipped. So memory stays proportional to the
file's bytes (plus the frames a caller asks `decode_frames` for): nothing is allocated from a
HEAD count that no payload backs.
"""

from __future__ import annotations

import os
import pathlib
from typing import Any

import numpy as np

from . import _container
from ._container import Chunk, parse_head, parse_meta, unpack
from ._errors import ApcaError, ApcaFormatError, ApcaVersionError
from ._files import atomic_write
from ._payloads import face_unchain, unpack_streams
from ._prediction import mesh_levels
from ._quantisation import dequantise, dequantise_model, undelta
from ._record import Record, Skin, quaternion_matrices
from ._zstd_planes import decode_ints

_MAX_EXPONENT = 8 * 64  # basis row scale exponents e (row step 2^(-e/8)), format limit


def decode(data: bytes) -> Record:
    """Parse and dequantise a .apca file held in memory; raises `ApcaFormatError` on bad bytes."""
    minor, chunks = unpack(data)
    offsets = [c.offset for c in chunks]
    by_type, head = _index_chunks(chunks, offsets, minor)
    _container.check_stream_sizes(head, by_type)
    F, V, T, ks = head["F"], head["V"], head["T"], head["k"]
    if head["entropy"] in _container.ANS_CODECS:
        return _decode_ans(data, head, by_type, offsets, minor)
    _decode_skin(data, head, by_type, minor)  # none in codec 1: refuses stray skin chunks
    codes = {}
    spans = {
        _container.MEAN: (V, 3),
        _container.BASES: (sum(ks) * V,),
        _container.COEFFS: (F, sum(ks)),
        _container.AFFINE: (F, 12),
        _container.FACES: (T, 3),
    }
    for ctype, shape in spans.items():
        if ctype == _container.AFFINE and not head["affine"]:
            if ctype in by_type:
                raise ApcaFormatError(
                    "AFFINE chunk present but HEAD says affine is false", offset=by_type[ctype][1]
                )
            continue
        if ctype == _container.FACES and ctype not in by_type:
            if T:
                raise ApcaFormatError(
                    f"HEAD promises {T} faces but the FACES chunk is missing", offset=offsets[0]
                )
            continue
        if ctype not in by_type:
            raise ApcaFormatError(
                f"required chunk {_container.CHUNK_NAMES[ctype]} is missing", offset=len(data)
            )
        payload, at = by_type[ctype]
        count = int(np.prod(shape))
        codes[ctype] = decode_ints(
            payload, count, what=_container.CHUNK_NAMES[ctype], offset=at
        ).reshape(shape)
    faces = None
    if _container.FACES in codes:
        faces = codes[_container.FACES]
        if faces.size and (faces.min() < 0 or faces.max() >= V):
            raise ApcaFormatError(
                f"face indices must lie in [0, {V - 1}], got [{faces.min()}, {faces.max()}]",
                offset=by_type[_container.FACES][1],
            )
        faces = faces.astype(np.int32)
    split = np.cumsum([0, *ks])
    qbases = [
        codes[_container.BASES][split[a] * V : split[a + 1] * V].reshape(ks[a], V) for a in range(3)
    ]
    qcoeffs = undelta(codes[_container.COEFFS])
    qcoeffs = [qcoeffs[:, split[a] : split[a + 1]] for a in range(3)]
    qaffine = undelta(codes[_container.AFFINE]) if head["affine"] else None
    meta = parse_meta(*by_type[_container.META]) if _container.META in by_type else {}
    params = dict(head.get("encoder") or {}, version=f"{_container.MAJOR}.{minor}")
    return record_from_parts(
        undelta(codes[_container.MEAN]),
        qbases,
        qcoeffs,
        qaffine,
        head["steps"],
        faces=faces,
        fps=head["fps"],
        metadata=meta,
        params=params,
    )


def ans_codes(data: bytes) -> tuple[dict[str, Any], dict, Any, tuple]:
    """(HEAD, {chunk name: (payload, offset)}, mesh levels or None, the integer codes of
    `unpack_streams`) of an entropy codec 2/3 file, by the decoder's own steps (tests and tools
    that look at the codes: spec vectors, re-packing)."""
    minor, chunks = unpack(data)
    offsets = [c.offset for c in chunks]
    by_type, head = _index_chunks(chunks, offsets, minor)
    payloads, _, levels, parts = _ans_parts(data, head, by_type, offsets, minor)
    return head, payloads, levels, parts


def _decode_ans(data: bytes, head: dict[str, Any], by_type, offsets, minor: int) -> Record:
    """Format 1.1/1.2 streams (entropy codec 2 or 3): ANS blocks with mesh or index prediction."""
    payloads, faces, levels, parts = _ans_parts(data, head, by_type, offsets, minor)
    for a, e in enumerate(parts[2]):
        if e.size and (e.min() < 0 or e.max() > _MAX_EXPONENT):
            raise ApcaFormatError(
                f"BASES: axis {a} exponents must lie in [0, {_MAX_EXPONENT}], got [{e.min()}, "
                f"{e.max()}]",
                offset=by_type[_container.BASES][1],
            )
    F = head["F"]
    mean, bases, coeffs, affine = dequantise_model(*parts, head["steps"], scaled=_scaled_in_place)
    if affine is None:
        affine = _identity_track(F)
    skin = _decode_skin(data, head, by_type, minor)
    meta = parse_meta(*by_type[_container.META]) if _container.META in by_type else {}
    params = dict(head.get("encoder") or {}, version=f"{_container.MAJOR}.{minor}")
    return Record(
        mean=mean,
        bases=bases,
        coeffs=coeffs,
        affine=affine,
        faces=faces,
        fps=float(head["fps"]),
        metadata=meta,
        params=params,
        skin=skin,
    )


def _scaled_in_place(q: np.ndarray, row_steps: np.ndarray) -> np.ndarray:
    """codes · row_steps[:, None] written over the int64 codes q [k, V] where they are the
    decoder's own C-contiguous array (fresh pages cost more than the products on some
    machines); NumPy's product otherwise. The same binary64 values either way."""
    if q.dtype != np.int64 or not q.flags.c_contiguous or not q.flags.writeable:
        return q * row_steps[:, None]
    from ._decode_kernel import scale_rows

    out = q.view(np.float64)
    scale_rows(q, np.ascontiguousarray(row_steps, np.float64), out)
    return out


def _decode_skin(data: bytes, head: dict[str, Any], by_type, minor: int) -> Skin | None:
    """SKIN and JOINTS (spec §6.7): required with HEAD.skin (format 1.4), refused without."""
    chunks = {name: by_type.get(getattr(_container, name)) for name in ("SKIN", "JOINTS")}
    if "skin" not in head:
        for name, found in chunks.items():
            if found is not None:
                raise ApcaFormatError(f"{name} chunk present but HEAD has no skin", offset=found[1])
        return None
    if minor < _container.MINOR_OF_SKIN:
        raise ApcaFormatError(
            f"HEAD skin needs format 1.{_container.MINOR_OF_SKIN}, the file says 1.{minor}",
            offset=by_type[_container.HEAD][1],
        )
    if "tree" in head["skin"] and minor < _container.MINOR_OF_SKIN_TREE:
        raise ApcaFormatError(
            f"HEAD skin.tree needs format 1.{_container.MINOR_OF_SKIN_TREE}, the file says "
            f"1.{minor}",
            offset=by_type[_container.HEAD][1],
        )
    if "keys" in head["skin"] and minor < _container.MINOR_OF_SKIN_KEYS:
        raise ApcaFormatError(
            f"HEAD skin.keys needs format 1.{_container.MINOR_OF_SKIN_KEYS}, the file says "
            f"1.{minor}",
            offset=by_type[_container.HEAD][1],
        )
    for name, found in chunks.items():
        if found is None:
            raise ApcaFormatError(f"required chunk {name} is missing", offset=len(data))
    from ._skin_codec import unpack_skin

    return unpack_skin(
        chunks, head, n_frames=head["F"], skew=head["entropy"] == _container.ENTROPY_ANS_CONTEXT
    )


def _ans_parts(data: bytes, head: dict[str, Any], by_type, offsets, minor: int):
    """The payloads, faces, mesh levels and integer codes of an entropy 2/3 file."""
    F, V, T, ks = head["F"], head["V"], head["T"], head["k"]
    need = ["MEAN", "BASES", "COEFFS"] + (["AFFINE"] if head["affine"] else [])
    payloads = {}
    for name in need:
        ctype = getattr(_container, name)
        if ctype not in by_type:
            raise ApcaFormatError(f"required chunk {name} is missing", offset=len(data))
        payloads[name] = by_type[ctype]
    if not head["affine"] and _container.AFFINE in by_type:
        raise ApcaFormatError(
            "AFFINE chunk present but HEAD says affine is false",
            offset=by_type[_container.AFFINE][1],
        )
    faces = None
    if T:
        if _container.FACES not in by_type:
            raise ApcaFormatError(
                f"HEAD promises {T} faces but the FACES chunk is missing", offset=offsets[0]
            )
        payload, at = by_type[_container.FACES]
        faces = _decode_faces(payload, at, head, minor)
        if faces.size and (faces.min() < 0 or faces.max() >= V):
            raise ApcaFormatError(
                f"face indices must lie in [0, {V - 1}], got [{faces.min()}, {faces.max()}]",
                offset=at,
            )
        faces = faces.astype(np.int32)
    elif _container.FACES in by_type:
        # T = 0: a FACES chunk may still be present (codec 1 writes one for an empty face
        # list); it must then hold no codes (spec §9.3), as in the codec-1 path above.
        payload, at = by_type[_container.FACES]
        decode_ints(payload, 0, what="FACES", offset=at)
        faces = np.zeros((0, 3), np.int32)  # an empty face list, as the codec-1 path returns
    levels = mesh_levels(faces, V) if head["predict"] == _container.PREDICT_MESH else None
    parts = unpack_streams(
        payloads,
        F=F,
        V=V,
        ks=ks,
        affine=head["affine"],
        levels=levels,
        w_mean=head["predict_w"],
        entropy=head["entropy"],
    )
    return payloads, faces, levels, parts


def _decode_faces(payload: bytes, at: int, head: dict[str, Any], minor: int) -> np.ndarray:
    """FACES of an entropy codec 2/3 file by its HEAD.faces codec (spec §6.4, §6.6, §6.6.1)."""
    T, V = head["T"], head["V"]
    codec = head.get("faces", _container.FACES_CHAIN)
    if codec == _container.FACES_CHAIN:
        return face_unchain(decode_ints(payload, 3 * T, what="FACES", offset=at).reshape(T, 3))
    if minor < _container.MINOR_OF_FACES[codec]:
        raise ApcaFormatError(
            f"HEAD faces {codec} needs format 1.{_container.MINOR_OF_FACES[codec]}, the file "
            f"says 1.{minor}",
            offset=at,
        )
    from ._connectivity import decode_faces, decode_faces_sweep  # numba on first use

    if codec == _container.FACES_SWEEP:
        return decode_faces_sweep(payload, n_faces=T, n_vertices=V, offset=at)
    return decode_faces(
        payload,
        n_faces=T,
        n_vertices=V,
        implicit=codec == _container.FACES_REORDERED,
        offset=at,
    )


def record_from_parts(
    qmean, qbases, qcoeffs, qaffine, steps, *, faces=None, fps=24.0, metadata=None, params=None
) -> Record:
    """Dequantise integer codes with the formulas of spec/apca.md §5."""
    n_frames = len(qcoeffs[0])
    if qaffine is None:
        affine = _identity_track(n_frames)
    else:
        affine = np.zeros((n_frames, 4, 4))
        affine[:, :3, :3] = dequantise(qaffine[:, :9], steps["lin"]).reshape(-1, 3, 3)
        affine[:, :3, 3] = dequantise(qaffine[:, 9:], steps["trans"])
        affine[:, 3, 3] = 1.0
    return Record(
        mean=dequantise(qmean, steps["mean"]),
        bases=tuple(dequantise(qbases[a], steps["bases"][a]) for a in range(3)),
        coeffs=tuple(dequantise(qcoeffs[a], steps["coeffs"][a]) for a in range(3)),
        affine=affine,
        faces=faces,
        fps=float(fps),
        metadata=metadata or {},
        params=params or {},
    )


def _identity_track(n_frames: int) -> np.ndarray:
    """A_t = I for every frame, as a read-only broadcast view: no memory for the F frames a file
    without AFFINE (and with k = 0, without COEFFS) may promise with no payload behind them."""
    return np.broadcast_to(np.eye(4), (n_frames, 4, 4))


def decode_frames(record: Record, start: int = 0, stop: int | None = None) -> np.ndarray:
    """Frames [start, stop) as float32 [stop − start, V, 3]; only those frames are computed.

    A frame decodes to the same bits whatever range it is asked for in (a chunked decode
    equals the whole one), and at most 2 × 63 frames beyond the range are computed.
    """
    n = record.n_frames
    stop = n if stop is None else stop
    if not 0 <= start <= stop <= n:
        raise ValueError(f"frame range [{start}, {stop}) must lie within [0, {n}]")
    # Float32 GEMMs (twice the speed of float64; the result is float32 anyway) into contiguous
    # planes, one per axis, the mean riding along as a constant coefficient; then one compiled
    # pass applies A_t and interleaves (see _decode_kernel: in NumPy that pass cost more than the
    # GEMMs).
    from ._decode_kernel import interleave

    v = record.n_vertices
    try:
        out = np.empty((stop - start, v, 3), np.float32)
    except MemoryError as err:
        # The output itself is what the caller asked for; say how large it is.
        size = 12 * (stop - start) * v
        raise ApcaError(
            f"frames [{start}, {stop}) of {v} vertices need {size / 2**30:.1f} GiB, more than "
            "this process can allocate; decode fewer frames at a time"
        ) from err
    g = [_stack32([record.bases[r], record.mean[None, :, r]]) for r in range(3)]
    affine = record.affine[start:stop]
    if np.array_equal(affine, np.broadcast_to(np.eye(4), affine.shape)):
        affine = None
    # Blocks aligned to frame multiples of _BLOCK, each computed whole: BLAS rounding depends on
    # the GEMM's shape, so the same block shape for a frame gives the same bits in any range;
    # a block's planes also stay in cache for the interleave.
    # Overflow (a damaged file may overflow float32 on the way) is checked by the interleave
    # pass as it writes the output, not by another pass over it; raised once, below.
    # One planes buffer for every block (a fresh one per block cost more in new pages than
    # its GEMMs on some machines).
    buffer = np.empty(3 * min(_BLOCK, n - (start - start % _BLOCK)) * v, np.float32)
    finite = True
    with np.errstate(over="ignore", invalid="ignore"):
        for b0 in range(start - start % _BLOCK, stop, _BLOCK):
            b1 = min(b0 + _BLOCK, n)
            planes = buffer[: 3 * (b1 - b0) * v].reshape(3, b1 - b0, v)
            for r in range(3):
                np.matmul(
                    _stack32([record.coeffs[r][b0:b1].T, np.ones((1, b1 - b0))]).T,
                    g[r],
                    out=planes[r],
                )
            lo, hi = max(start, b0), min(stop, b1)
            block = out[lo - start : hi - start]
            if record.skin is None:
                finite &= interleave(
                    planes,
                    lo - b0,
                    None if affine is None else affine[lo - start : hi - start],
                    block,
                )
            else:
                interleave(planes, lo - b0, None, block)
                _skin_block(record.skin, lo, block)
                if affine is not None:
                    a = affine[lo - start : hi - start].astype(np.float32)
                    block[:] = np.einsum("nvj,nij->nvi", block, a[:, :3, :3]) + a[:, None, :3, 3]
                finite &= bool(np.isfinite(block).all())
    # Steps and codes are each in range, but their products can still overflow float32.
    if not finite:
        raise ApcaFormatError(
            f"frames [{start}, {stop}) decode to values beyond float32 (the steps and codes of "
            "the file overflow)"
        )
    return out


_BLOCK = 64


def _skin_block(skin: Skin, t0: int, block: np.ndarray) -> None:
    """block float32 [n, V, 3] of rest-space shapes Y_t, t = t0 … t0 + n − 1, skinned in place:
    S_t(v) = sum_k w_{v,k} (R_{t,b} Y_t(v) + tau_{t,b}) (spec/apca.md, skinned records)."""
    from ._decode_kernel import skin as skin_kernel

    m = np.empty((len(block), skin.n_bones, 3, 4), np.float32)
    m[..., :3] = quaternion_matrices(skin.rotations[t0 : t0 + len(block)])
    m[..., 3] = skin.translations[t0 : t0 + len(block)]
    skin_kernel(block, np.ascontiguousarray(skin.weights, dtype=np.float32), skin.indices, m)


def _stack32(rows) -> np.ndarray:
    """Row blocks stacked straight into one float32 array (no float64 temporary)."""
    out = np.empty((sum(len(r) for r in rows), rows[0].shape[1]), np.float32)
    at = 0
    with np.errstate(over="ignore"):  # decode_frames checks its output for overflow
        for r in rows:
            out[at : at + len(r)] = r
            at += len(r)
    return out


def read(path: str | os.PathLike) -> Record:
    """Read and decode a .apca file; errors name the file."""
    path = pathlib.Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ApcaError(f"{path}: cannot read ({err.strerror or err})") from err
    try:
        return decode(data)
    except ApcaError as err:
        raise type(err)(f"{path}: {err}") from err


def write(path: str | os.PathLike, data: bytes) -> None:
    """Write `data` atomically: a temporary file in the same folder, then a rename."""
    atomic_write(pathlib.Path(path), lambda fh: fh.write(data))


def info(data: bytes) -> dict[str, Any]:
    """Header fields, chunk sizes and rate of a .apca file, as a JSON-ready dict."""
    minor, chunks = unpack(data)
    offsets = [c.offset for c in chunks]
    by_type, head = _index_chunks(chunks, offsets, minor)
    ans = head["entropy"] in _container.ANS_CODECS
    return {
        "version": f"{_container.MAJOR}.{minor}",
        "bytes": len(data),
        "frames": head["F"],
        "vertices": head["V"],
        "faces": head["T"],
        "fps": head["fps"],
        "bases": dict(zip("xyz", head["k"])),
        "affine": head["affine"],
        "entropy": head["entropy"],
        # HEAD.faces (spec §4): None where FACES is absent or raw (entropy codec 1)
        "faces_codec": head.get("faces", _container.FACES_CHAIN) if head["T"] and ans else None,
        # the vertices are numbered in the traversal's order (encoded with `reorder`)
        "reordered": ans and head.get("faces") == _container.FACES_REORDERED,
        "bpvf": 8.0 * len(data) / (head["F"] * head["V"]),
        "bpvf_without_faces": 8.0
        * (
            len(data) - len(by_type[_container.FACES][0])
            if _container.FACES in by_type
            else len(data)
        )
        / (head["F"] * head["V"]),
        # HEAD.skin (since 1.4): bones B, influences K, weight bits q, steps, time predictor
        "skin": head.get("skin"),
        "chunks": [
            {
                "type": _container.CHUNK_NAMES.get(c.type, f"unknown({c.type})"),
                "offset": o,
                "bytes": len(c.payload),
                "required": c.required,
            }
            for c, o in zip(chunks, offsets)
        ],
        "encoder": head.get("encoder"),
    }


# Known chunks whose required flag §3 makes "set" in every file: a writer that clears it breaks
# the format (an older reader would skip the chunk), so a reader refuses it.
_ALWAYS_REQUIRED = (
    _container.HEAD,
    _container.MEAN,
    _container.BASES,
    _container.COEFFS,
    _container.SKIN,
    _container.JOINTS,
)


def _index_chunks(
    chunks: list[Chunk], offsets: list[int], minor: int
) -> tuple[dict[int, tuple[bytes, int]], dict[str, Any]]:
    """({known type: (payload, offset)}, parsed HEAD), refusing what §3, §8 and §9.3 refuse of
    the chunk list: HEAD not first, a known type twice, an unknown required chunk (a version
    error in a newer minor's file), a required flag clear where §3 makes it set."""
    if not chunks or chunks[0].type != _container.HEAD:
        raise ApcaFormatError(
            "the first chunk must be HEAD",
            offset=offsets[0] if offsets else _container.PREAMBLE_SIZE,
        )
    found: dict[int, tuple[bytes, int]] = {}
    for c, at in zip(chunks, offsets):
        if c.type in _container.CHUNK_NAMES:
            if c.type in found:
                raise ApcaFormatError(
                    f"chunk {_container.CHUNK_NAMES[c.type]} appears twice", offset=at
                )
            found[c.type] = (c.payload, at)
        elif c.required and minor > _container.MINOR:
            # A newer minor version's feature (spec §8): the version, not the bytes, is at fault.
            raise ApcaVersionError(
                f"at byte {at}: chunk type {c.type} is marked required and this decoder does not "
                f"know it: the file is format {_container.MAJOR}.{minor}, this decoder reads up "
                f"to {_container.MAJOR}.{_container.MINOR}"
            )
        elif c.required:
            raise ApcaFormatError(f"unknown chunk type {c.type} is marked required", offset=at)
    head = parse_head(*found[_container.HEAD])
    must = list(_ALWAYS_REQUIRED) + [_container.AFFINE]
    if head.get("predict") == _container.PREDICT_MESH:
        must.append(_container.FACES)
    for c, at in zip(chunks, offsets):
        if c.type in must and not c.required:
            why = " with HEAD predict 1" if c.type == _container.FACES else ""
            raise ApcaFormatError(
                f"chunk {_container.CHUNK_NAMES[c.type]} has its required flag clear{why} "
                "(spec §3: it must be set)",
                offset=at,
            )
    return found, head
