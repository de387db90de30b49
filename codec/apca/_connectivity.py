"""FACES codecs 2 and 3 (format 1.3): the triangle list by a gate traversal, in the caller's
vertex numbering or in the traversal's own (`reorder`); codec 4 (format 1.5): by a vertex sweep
in the caller's numbering (`encode_faces_sweep`, kernel in `_sweep_kernel`).

The decoder grows the mesh one triangle at a time across the open edges ("gates") of the
triangles it already has, as Edgebreaker does (Rossignac 1999): each gate says whether a
triangle lies across it and whether that triangle's third corner is a vertex not reached yet,
the previous or next vertex on the boundary, or another reached vertex. A new vertex's index is
coded against predictions that coherent numberings satisfy (the last new index + 1, the gate's
indices ± 1, the index parallelogram u + v − w), else as its rank among the unreached vertices
relative to the gate's larger index + 1 (a seed corner: the last new index + 1; Fenwick
tree). Symbols go to context streams (the decision contexts are the gate ends' triangle counts,
as valence coders use: Touma & Gotsman 1998); each stream is one rANS block of `_rans`, and
only the counts that no earlier block implies are stated. With `reorder` the vertices are
renumbered in the order the traversal reaches them, so new vertices cost nothing (the
Edgebreaker setting).

Kept exactly: the set of oriented triangles (each decoded triangle is a rotation of an input
triangle with the same orientation, duplicates included), so every mesh is accepted — open,
closed, several components, isolated (unreferenced) vertices, non-manifold and inconsistently
oriented edges, degenerate triangles; what the traversal cannot cross it restarts from a seed
triangle. Not kept: the triangle order and the first corner of each triangle (spec §6.6).

Codec 4 visits the vertices in index order and codes each triangle at its largest index v, in
fans around v that start at an open edge named by its rank along the boundary near v − 1 (spec
§6.6.1): files numbered by a scan or sweep (each vertex next to the one before) cost fewer bits
than with the traversal, whose new indices are guesses; the encoder writes the smaller.

based on: Rossignac, "Edgebreaker: connectivity compression for triangle meshes", IEEE TVCG
5(1), 1999; Touma & Gotsman, "Triangle mesh compression", Graphics Interface 1998; Fenwick, "A
new data structure for cumulative frequency tables", Software: Practice and Experience 24(3),
1994.
"""

from __future__ import annotations

import numpy as np

from ._container import FACES_SWEEP, FACES_TRAVERSAL
from ._errors import ApcaFormatError
from ._rans import BlockReader, BlockWriter, _varint

_MESSAGES = {
    1: "a symbol stream ran out or holds a value outside its range",
    2: "a vertex index outside [0, V) or a new vertex when all are reached",
    3: "a boundary neighbour that does not exist",
    4: "symbols left over after the last triangle",
}


def _kernel():
    from . import _connectivity_kernel  # numba on first use

    return _connectivity_kernel


def encode_faces(faces, n_vertices: int, *, implicit: bool = False) -> bytes:
    """FACES payload of codec 2 for `faces` int [T, 3] (T ≥ 1) over `n_vertices` vertices;
    `implicit`: the faces are numbered in traversal order (`traversal_order`), so new vertices
    are not coded (HEAD faces 3)."""
    return _payload(*_traversal_symbols(faces, n_vertices, implicit), _kernel())


def _traversal_symbols(faces, n_vertices: int, implicit: bool):
    """(wide-layout stream, value, visiting order, context cap) that codec 2 or 3 codes."""
    k = _kernel()
    f = np.ascontiguousarray(faces, dtype=np.int64)
    tries = []
    # The vertex-index heap (order 1) follows coherent numberings; the spiral (order 0) suits
    # the others and the traversal's own numbering; fewer contexts suit small meshes. The
    # choice goes by estimated bits (an ANS coder codes within a few bytes of them), and only
    # the chosen symbols are coded. The heap costs a second traversal: it is tried on meshes
    # up to PRIORITY_TRY triangles, where it won 5 % (chickenCrossing); on the larger shared
    # clips it won 1 % or lost 23 %.
    tried = (0, 1) if not implicit and len(f) <= PRIORITY_TRY else (0,)
    for visit in tried:
        sid, val, _ = k.encode_faces(f, int(n_vertices), bool(implicit), visit)
        tries += [(_estimate(sid, val, cap, k), visit, cap, sid, val) for cap in _CAPS]
    _, visit, cap, sid, val = min(tries, key=lambda t: t[:3])
    return sid, val, visit, cap


def encode_faces_kept(faces, n_vertices: int) -> tuple[int, bytes]:
    """(HEAD faces, payload): the smaller of codec 2 and codec 4 for `faces` int [T, 3]
    (T ≥ 1), codec 2 on a tie. Both symbol sequences are made; only the payload whose floor
    (`_floor_bytes`) could still beat the other's coded size is coded too."""
    k, sk = _kernel(), _sweep_kernel()
    sid, val, visit, cap = _traversal_symbols(faces, n_vertices, False)
    s_sid, s_val = sk.encode_faces(np.ascontiguousarray(faces, dtype=np.int64), int(n_vertices))
    trav = (
        FACES_TRAVERSAL,
        _floor_bytes(narrow_streams(cap, k)[sid], val),
        lambda: _payload(sid, val, visit, cap, k),
    )
    sweep = (FACES_SWEEP, _floor_bytes(s_sid, s_val), lambda: _sweep_payload(s_sid, s_val, sk))
    first, other = sorted([trav, sweep], key=lambda t: t[1])
    coded = [(first[0], first[2]())]
    if other[1] <= len(coded[0][1]):
        coded.append((other[0], other[2]()))
    return min(coded, key=lambda t: (len(t[1]), t[0]))


def _floor_bytes(stream: np.ndarray, val: np.ndarray) -> int:
    """Fewer bytes than any payload of these symbols can take: each stream's empirical entropy
    (values beyond ±31 merged, which only lowers it) bounds every code that uses one
    distribution per stream (Gibbs' inequality), which a block's ANS model or raw varints are;
    ANS's final state may hold up to FLOOR_SLACK bytes of them."""
    pairs = stream.astype(np.int64) * 64 + np.clip(val + 32, 0, 63)
    joint = np.bincount(pairs)
    per_stream = np.bincount(np.arange(joint.size) // 64, weights=joint)
    p = joint[joint > 0]
    n = per_stream[np.arange(joint.size)[joint > 0] // 64]
    return int(-(p * np.log2(p / n)).sum() / 8) - FLOOR_SLACK


FLOOR_SLACK = 16


def _estimate(wide: np.ndarray, val: np.ndarray, cap: int, k) -> float:
    """About the bits of a payload: each stream's empirical entropy plus 40 bits of header."""
    narrow = narrow_streams(cap, k)[wide]
    pairs = narrow * 64 + np.clip(val + 32, 0, 63)  # symbols beyond ±31 only in big streams
    joint = np.bincount(pairs)
    per_stream = np.bincount(np.arange(joint.size) // 64, weights=joint)
    p = joint[joint > 0]
    n = per_stream[np.arange(joint.size)[joint > 0] // 64]
    return float(-(p * np.log2(p / n)).sum() + 40 * np.count_nonzero(per_stream))


_CAPS = (0, 1, 2, 3, 5)  # context caps the encoder tries (any of 0..5 decodes)
PRIORITY_TRY = 8192  # most triangles for which the encoder also tries visiting order 1


def narrow_streams(cap: int, k) -> np.ndarray:
    """Payload stream of each wide-layout stream for context cap `cap` (spec §6.6):
    FACE[κ], NEW[κ] with κ = h (h + 1) / 2 + l, h ≥ l the two of min(nf[u] − 1, cap) and
    min(nf[v] − 1, cap) (the gate's direction adds little and doubles the contexts), then the
    rest."""
    n = (cap + 1) * (cap + 2) // 2
    a, b = np.divmod(np.arange(k.N_CTX), k.MAX_CAP + 1)
    a, b = np.minimum(a, cap), np.minimum(b, cap)
    hi, lo = np.maximum(a, b), np.minimum(a, b)
    ctx = hi * (hi + 1) // 2 + lo
    rest = np.arange(k.N_STREAMS - 2 * k.N_CTX) + 2 * n
    return np.concatenate([ctx, n + ctx, rest]).astype(np.int64)


def _counted(remap: np.ndarray, k) -> np.ndarray:
    """The payload streams whose symbol counts the header states: FACE[κ], SLOT[i], RANK and
    SEED; the others' counts follow from the values of the blocks before them."""
    n = int(remap[k.S_NEW])
    return np.r_[np.arange(n), remap[k.S_SLOT : k.S_SEED + 1]].astype(np.int64)


def _payload(wide: np.ndarray, val: np.ndarray, visit: int, cap: int, k) -> bytes:
    """The payload of the symbols (wide-layout stream, value) in coding order."""
    remap = narrow_streams(cap, k)
    narrow = remap[wide]
    order = _stream_order(narrow)
    n_streams = int(remap[-1]) + 1
    counts = np.bincount(narrow, minlength=n_streams)
    blocks = np.split(val[order], np.cumsum(counts)[:-1])
    head = bytes([visit, cap]) + b"".join(_varint(int(n)) for n in counts[_counted(remap, k)])
    writer = BlockWriter(skew=True)
    for block in blocks:
        writer.block(block)
    return head + writer.finish()


def _read_blocks(reader, stated: list[int], remap: np.ndarray, k) -> list[np.ndarray]:
    """Every stream's block in payload order; the counts not stated in the header are the
    numbers of values that lead into each stream (spec §6.6): NEW[κ] the 0s of FACE[κ], KNOWN
    the 1s of all NEW, OTHER the 2s of KNOWN, SEED_KNOWN the 1s of SEED, MANT[e] the values
    ±e of OTHER, RANK and SEED_KNOWN."""
    n = int(remap[k.S_NEW])
    it = iter(stated)
    blocks = [reader.read(next(it)) for _ in range(n)]  # FACE
    blocks += [reader.read(int(np.count_nonzero(b == 0))) for b in blocks[:n]]  # NEW
    blocks.append(reader.read(sum(int(np.count_nonzero(b == 1)) for b in blocks[n:])))  # KNOWN
    blocks.append(reader.read(int(np.count_nonzero(blocks[-1] == 2))))  # OTHER
    blocks += [reader.read(next(it)) for _ in range(k.N_SLOTS + 2)]  # SLOT, RANK, SEED
    blocks.append(reader.read(int(np.count_nonzero(blocks[-1] == 1))))  # SEED_KNOWN
    ints = np.concatenate([blocks[int(remap[s])] for s in (k.S_OTHER, k.S_RANK, k.S_SEED_KNOWN)])
    exps = np.bincount(np.clip(np.abs(ints), 0, k.MAX_EXP + 1), minlength=k.MAX_EXP + 2)
    blocks += [reader.read(int(c)) for c in exps[2 : k.MAX_EXP + 1]]
    return blocks


def _stated_counts(data: bytes, pos: int, n: int, *, codec: int, offset: int):
    """The n varint stream counts at data[pos:] (at most 6 bytes and < 2³² each, §6.3) and the
    position after them."""
    counts = []
    for _ in range(n):
        value, shift = 0, 0
        while True:
            if pos >= len(data) or shift > 35:
                raise ApcaFormatError(
                    f"FACES codec {codec}: stream counts truncated", offset=offset + pos
                )
            byte = data[pos]
            pos += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                break
        if value >= 1 << 32:
            raise ApcaFormatError(
                f"FACES codec {codec}: stream count {value} exceeds 32 bits",
                offset=offset + pos - 1,
            )
        counts.append(value)
    return counts, pos


def decode_faces(
    payload: bytes, *, n_faces: int, n_vertices: int, implicit: bool, offset: int
) -> np.ndarray:
    """Inverse of `encode_faces`: int32 [T, 3]; ApcaFormatError on any inconsistency."""
    k = _kernel()
    data = bytes(payload)
    if len(data) < 2 or data[0] > (0 if implicit else 1) or data[1] > k.MAX_CAP:
        raise ApcaFormatError(
            f"FACES codec 2: expected a visiting order {'0' if implicit else '0 or 1'} and a "
            f"context cap in [0, {k.MAX_CAP}], got {data[:2].hex(' ') or 'end of payload'}",
            offset=offset,
        )
    remap = narrow_streams(data[1], k)
    n_counted = len(_counted(remap, k))
    counts, pos = _stated_counts(data, 2, n_counted, codec=2, offset=offset)
    bound = 14 * n_faces + 16
    # the derived counts are at most the stated ones (FACE ≥ NEW ≥ KNOWN ≥ OTHER, SEED ≥
    # SEED_KNOWN) plus one mantissa per integer: bounding the stated ones bounds the work
    if sum(counts) > bound:
        raise ApcaFormatError(
            f"FACES codec 2: {sum(counts)} symbols for {n_faces} triangles (at most {bound})",
            offset=offset + 2,
        )
    reader = BlockReader(data[pos:], what="FACES", offset=offset + pos, skew=True)
    values, starts = reader.run(k.read_streams, np.array(counts, np.int64), remap)
    reader.finish()
    out, code, stream = k.decode_faces(
        values,
        starts,
        remap,
        int(n_faces),
        int(n_vertices),
        bool(implicit),
        int(data[0]),
    )
    if code:
        raise ApcaFormatError(
            f"FACES codec 2: {_MESSAGES[int(code)]} (stream {int(stream)})", offset=offset
        )
    return out


def traversal_order(faces, n_vertices: int) -> np.ndarray:
    """The vertex order of `reorder`: int64 [V], new vertex i is input vertex order[i] — the
    vertices in the order the traversal reaches them, then the unreferenced ones by index."""
    k = _kernel()
    f = np.ascontiguousarray(faces, dtype=np.int64)
    _, _, reach = k.encode_faces(f, int(n_vertices), False, 0)
    rest = np.setdiff1d(np.arange(n_vertices), reach)
    return np.concatenate([reach, rest]).astype(np.int64)


def canonical_faces(faces) -> np.ndarray:
    """The triangles rotated to their lexicographically least rotation (the one starting at the
    smallest index; of (5, 5, 6) and (5, 6, 5), the first), sorted: equal for two face lists
    exactly when they hold the same oriented triangles (what codecs 2 and 4 keep)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    rows = np.arange(len(f))[:, None]
    rots = [f[rows, (r + np.arange(3)) % 3] for r in range(3)]
    g = rots[0]
    for h in rots[1:]:
        less = (h[:, 0] < g[:, 0]) | (h[:, 0] == g[:, 0]) & (
            (h[:, 1] < g[:, 1]) | (h[:, 1] == g[:, 1]) & (h[:, 2] < g[:, 2])
        )
        g = np.where(less[:, None], h, g)
    return g[np.lexsort(g.T[::-1])] if len(g) else g


def _sweep_kernel():
    from . import _sweep_kernel  # numba on first use

    return _sweep_kernel


_SWEEP_MESSAGES = {
    1: "a symbol stream ran out or holds a value outside its range",
    2: "a corner outside [0, v] or triangle counts that do not add up to T",
    3: "a boundary position or open edge that does not exist",
    4: "symbols left over after the last vertex",
}


def encode_faces_sweep(faces, n_vertices: int) -> bytes:
    """FACES payload of codec 4 (spec §6.7) for `faces` int [T, 3] over `n_vertices`
    vertices: the triangles by vertex sweep, in the caller's numbering."""
    k = _sweep_kernel()
    sid, val = k.encode_faces(np.ascontiguousarray(faces, dtype=np.int64), int(n_vertices))
    return _sweep_payload(sid, val, k)


def _sweep_payload(sid: np.ndarray, val: np.ndarray, k) -> bytes:
    order = _stream_order(sid)
    counts = np.bincount(sid, minlength=k.N_STREAMS)
    blocks = np.split(val[order], np.cumsum(counts)[:-1])
    stated = np.r_[counts[: k.N_COUNT + k.N_BDC], counts[k.S_MORE : k.S_CSEL]]
    head = b"".join(_varint(int(n)) for n in stated)
    writer = BlockWriter(skew=True)
    for block in blocks:
        writer.block(block)
    return head + writer.finish()


def _stream_order(stream: np.ndarray) -> np.ndarray:
    """The symbols' positions stream by stream, each stream in coding order (fewer than 256
    streams: numpy's radix sort)."""
    return np.argsort(stream.astype(np.uint8), kind="stable")


def _read_sweep_blocks(reader, stated: list[int], k) -> list[np.ndarray]:
    """Every stream's block in payload order; the counts not stated in the header (spec §6.6.1):
    BD[3 i + κ] (i ≥ 1) the 1s of BD[3 (i − 1) + κ], FAR the 1s of BD[9..11], CSEL the 0s of
    MORE, A and B the 0s of FAR, C the 1s of CSEL, MANT[e] the values ±e of A, B and C."""
    it = iter(stated)
    blocks = [reader.read(next(it)) for _ in range(k.N_COUNT + k.N_BDC)]  # COUNT, BD[κ], i = 0
    for _ in range(k.N_BDC * (k.N_UNARY - 1)):  # BD[3 i + κ]: the 1s of BD[3 (i − 1) + κ]
        blocks.append(reader.read(int(np.count_nonzero(blocks[-k.N_BDC] == 1))))
    last = blocks[k.S_FAR - k.N_BDC : k.S_FAR]
    blocks.append(reader.read(sum(int(np.count_nonzero(b == 1)) for b in last)))  # FAR
    escapes = int(np.count_nonzero(blocks[k.S_FAR] == 0))
    blocks += [reader.read(next(it)) for _ in range(k.N_MORE)]  # MORE
    more = blocks[k.S_MORE : k.S_CSEL]
    blocks.append(reader.read(sum(int(np.count_nonzero(b == 0)) for b in more)))  # CSEL
    blocks += [reader.read(escapes), reader.read(escapes)]  # A, B
    blocks.append(reader.read(int(np.count_nonzero(blocks[k.S_CSEL] == 1))))  # C
    ints = np.concatenate(blocks[k.S_A : k.S_MANT])
    exps = np.bincount(np.clip(np.abs(ints), 0, k.MAX_EXP + 1), minlength=k.MAX_EXP + 2)
    blocks += [reader.read(int(c)) for c in exps[2 : k.MAX_EXP + 1]]
    return blocks


def decode_faces_sweep(payload: bytes, *, n_faces: int, n_vertices: int, offset: int) -> np.ndarray:
    """Inverse of `encode_faces_sweep`: int32 [T, 3]; ApcaFormatError on any inconsistency."""
    k = _sweep_kernel()
    data = bytes(payload)
    counts, pos = _stated_counts(data, 0, k.N_STATED, codec=4, offset=offset)
    n_count = sum(counts[: k.N_COUNT])
    if n_count != n_vertices:
        raise ApcaFormatError(
            f"FACES codec 4: expected {n_vertices} vertex counts (COUNT), got {n_count}",
            offset=offset,
        )
    if sum(counts[k.N_COUNT :]) > 2 * n_faces:
        raise ApcaFormatError(
            f"FACES codec 4: {sum(counts[k.N_COUNT :])} BD and MORE symbols for {n_faces} "
            f"triangles (at most {2 * n_faces})",
            offset=offset,
        )
    reader = BlockReader(data[pos:], what="FACES", offset=offset + pos, skew=True)
    values = _read_sweep_blocks(reader, counts, k)
    reader.finish()
    starts = np.r_[0, np.cumsum([len(v) for v in values])].astype(np.int64)
    out, code, stream = k.decode_faces(
        np.concatenate(values).astype(np.int64), starts, int(n_faces), int(n_vertices)
    )
    if code:
        raise ApcaFormatError(
            f"FACES codec 4: {_SWEEP_MESSAGES[int(code)]} (stream {int(stream)})", offset=offset
        )
    return out
