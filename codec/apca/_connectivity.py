"""FACES codec 2 (format 1.3): the triangle list by a gate traversal, in the caller's vertex
numbering or in the traversal's own (`reorder`).

The decoder grows the mesh one triangle at a time across the open edges ("gates") of the
triangles it already has, as Edgebreaker does (Rossignac 1999): each gate says whether a
triangle lies across it and whether that triangle's third corner is a vertex not reached yet,
the previous or next vertex on the boundary, or another reached vertex. A new vertex's index is
coded against predictions that coherent numberings satisfy (the last new index + 1, the gate's
indices ± 1, the index parallelogram u + v − w), else as its rank among the unreached vertices
relative to the last new index + 1 (Fenwick tree). Symbols go to context streams (the decision
contexts are the gate ends' triangle counts, as valence coders use: Touma & Gotsman 1998); each
stream is one rANS block of `_rans`. With `reorder` the vertices are renumbered in the order the
traversal reaches them, so new vertices cost nothing (the Edgebreaker setting).

Kept exactly: the set of oriented triangles (each decoded triangle is a rotation of an input
triangle with the same orientation, duplicates included), so every mesh is accepted — open,
closed, several components, isolated (unreferenced) vertices, non-manifold and inconsistently
oriented edges, degenerate triangles; what the traversal cannot cross it restarts from a seed
triangle. Not kept: the triangle order and the first corner of each triangle (spec §6.6).

based on: Rossignac, "Edgebreaker: connectivity compression for triangle meshes", IEEE TVCG
5(1), 1999; Touma & Gotsman, "Triangle mesh compression", Graphics Interface 1998; Fenwick, "A
new data structure for cumulative frequency tables", Software: Practice and Experience 24(3),
1994.
"""

from __future__ import annotations

import numpy as np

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
    f = np.ascontiguousarray(faces, dtype=np.int64)
    # The vertex-index heap follows coherent numberings; the spiral (LIFO) suits the others and
    # the traversal's own numbering. Keep the smaller.
    tries = [
        _payload(f, int(n_vertices), bool(implicit), order)
        for order in (0, 1)[: 1 + (not implicit)]
    ]
    return min(tries, key=len)


def _payload(f: np.ndarray, n_vertices: int, implicit: bool, visit: int) -> bytes:
    k = _kernel()
    sid, val, _ = k.encode_faces(f, n_vertices, implicit, visit)
    order = np.argsort(sid, kind="stable")
    counts = np.bincount(sid, minlength=k.N_STREAMS)
    blocks = np.split(val[order], np.cumsum(counts)[:-1])
    head = bytes([visit]) + b"".join(_varint(int(n)) for n in counts[: k.N_COUNTED])
    writer = BlockWriter(skew=True)
    for b in blocks:
        writer.block(b)
    return head + writer.finish()


def _mantissa_counts(values: np.ndarray, counts: list[int], k) -> list[int]:
    """Symbols of each mantissa stream: one per value of exponent e ≥ 2 in the value streams."""
    starts = np.r_[0, np.cumsum(counts)]
    exps = np.concatenate(
        [np.abs(values[starts[s] : starts[s + 1]]) for s in (k.S_OTHER, k.S_RANK, k.S_SEED_KNOWN)]
    )
    return np.bincount(np.clip(exps, 0, k.MAX_EXP + 1), minlength=k.MAX_EXP + 2)[2 : k.MAX_EXP + 1]


def decode_faces(
    payload: bytes, *, n_faces: int, n_vertices: int, implicit: bool, offset: int
) -> np.ndarray:
    """Inverse of `encode_faces`: int32 [T, 3]; ApcaFormatError on any inconsistency."""
    k = _kernel()
    data = bytes(payload)
    if not data or data[0] > (0 if implicit else 1):
        raise ApcaFormatError(
            f"FACES codec 2: expected a visiting order {'0' if implicit else '0 or 1'}, got "
            f"{data[:1].hex() or 'end of payload'}",
            offset=offset,
        )
    pos, counts = 1, []
    for _ in range(k.N_COUNTED):
        value, shift = 0, 0
        while True:
            if pos >= len(data) or shift > 35:
                raise ApcaFormatError("FACES codec 2: stream counts truncated", offset=offset + pos)
            byte = data[pos]
            pos += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                break
        counts.append(value)
    bound = 14 * n_faces + 16
    if sum(counts) > bound:
        raise ApcaFormatError(
            f"FACES codec 2: {sum(counts)} symbols for {n_faces} triangles (at most {bound})",
            offset=offset + 1,
        )
    reader = BlockReader(data[pos:], what="FACES", offset=offset + pos, skew=True)
    values = [reader.read(n) for n in counts]
    counts += [int(n) for n in _mantissa_counts(np.concatenate(values), counts, k)]
    values += [reader.read(n) for n in counts[k.N_COUNTED :]]
    reader.finish()
    starts = np.r_[0, np.cumsum(counts)].astype(np.int64)
    out, code, stream = k.decode_faces(
        np.concatenate(values).astype(np.int64),
        starts,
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
    """The triangles rotated to start at their smallest index, sorted: equal for two face lists
    exactly when they hold the same oriented triangles (what codec 2 keeps)."""
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    r = np.argmin(f, axis=1)
    rows = np.arange(len(f))[:, None]
    g = f[rows, (r[:, None] + np.arange(3)) % 3]
    return g[np.lexsort(g.T[::-1])] if len(g) else g
