"""Regenerate the conformance vectors of this format version (run once per released version).

python spec/vectors/make.py   # writes the missing spec/vectors/*.apca, *.npz, vectors.json

Existing vectors are frozen: a new format version adds files, it never rewrites old ones. Two
kinds: `encoded()` runs the encoder on small clips (frozen as first written: later encoders may
write other bytes for the same clip), `built()` codes fixed integer models through the format's
writers alone (no search, no floating point before the bytes), so re-running this script
reproduces those bytes exactly (tests/test_vectors.py checks it). Each NAME.npz holds the
dequantised model and `frames`: the exact value of spec §5's formula over that model, rounded
once to float32 (`exact_frames`), not any decoder's output.
"""

import argparse
import hashlib
import json
import pathlib
import sys
from fractions import Fraction

import msgpack
import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parents[1]), str(HERE.parents[1] / "codec")]

import apca  # noqa: E402
import jaxsimp  # noqa: E402
from apca import _container, _search  # noqa: E402
from apca._container import Chunk, Envelope, file_bytes, pack, unpack  # noqa: E402
from apca._payloads import face_chain, pack_streams  # noqa: E402
from apca._prediction import mesh_levels  # noqa: E402
from apca._skin_codec import CodedSkin, key_frames  # noqa: E402
from apca._zstd_planes import encode_ints  # noqa: E402


def _tiny() -> tuple[np.ndarray, np.ndarray]:
    base = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    t = np.arange(3, dtype=np.float32)[:, None, None]
    frames = base[None] * (1 + 0.1 * t) + np.array([0.5, -0.25, 2.0], np.float32) * t
    frames[:, 3, 2] += 0.05 * np.sin(t[:, 0, 0])
    return frames, np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]], np.int32)


def _mixed_mesh() -> tuple[np.ndarray, np.ndarray]:
    """8 frames of a mesh that exercises FACES codec 2 (spec §6.6): an 8 × 8-vertex grid with a
    hole (boundaries), a closed tetrahedron (a second component), a fin of three triangles on one
    edge (non-manifold), a triangle of opposite orientation, 3 unreferenced vertices; vertices
    numbered at random (fixed seed), so that the chain differences of codec 1 cost more."""
    gx, gy = np.meshgrid(np.arange(8.0), np.arange(8.0), indexing="ij")
    grid = np.stack([gx.ravel(), gy.ravel(), np.zeros(64)], 1)
    quads = [
        (8 * i + j, 8 * (i + 1) + j, 8 * (i + 1) + j + 1, 8 * i + j + 1)
        for i in range(7)
        for j in range(7)
        if (i, j) not in ((2, 3), (2, 4))
    ]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    tet = np.array([[0, 0, 2], [1, 0, 2], [0, 1, 2], [0, 0, 3]], float) + [9, 0, 0]
    tris += [(64, 65, 66), (64, 67, 65), (64, 66, 67), (65, 67, 66)]
    fin = np.array([[0, 0, 4], [1, 0, 4], [0.5, 1, 4], [0.5, -1, 4], [0.5, 0, 5]], float)
    tris += [(68, 69, 70), (69, 68, 71), (69, 68, 72)]  # three triangles on the edge 68–69
    tris += [(0, 9, 1)]  # the grid's first quad once more, oriented the other way
    spare = np.array([[9, 9, 9], [-1, 2, 0], [3, -2, 1]], float)
    rest = np.concatenate([grid, tet, fin, spare])
    t = np.arange(8)[:, None, None]
    frames = rest[None] + 0.1 * np.sin(0.7 * t + rest[None, :, :1]) + 0.05 * t
    perm = np.random.default_rng(18).permutation(len(rest))  # old vertex perm[i] is new i
    new = np.empty_like(perm)
    new[perm] = np.arange(len(perm))
    return frames[:, perm].astype(np.float32), new[np.array(tris)].astype(np.int32)


def _sweep_mesh() -> tuple[np.ndarray, np.ndarray]:
    """8 frames of a mesh for FACES codec 4 (spec §6.6.1), numbered the way a scan would: a
    10 × 10-vertex grid with a hole (boundaries) numbered row by row, every other row backwards
    (where codec 4 is smaller than codec 2), 2 unreferenced vertices after its fifth row and 1 at
    the end, a closed tetrahedron (a second component), a fin of three triangles on one edge
    (non-manifold) and the grid's first triangle once more, oriented the other way; the triangles
    listed in random order (fixed seed), so that the chain differences of codec 1 cost more."""
    n = 10
    gx, gy = np.meshgrid(np.arange(float(n)), np.arange(float(n)), indexing="ij")
    grid = np.stack([gx.ravel(), gy.ravel(), np.zeros(n * n)], 1)
    quads = [
        (n * i + j, n * (i + 1) + j, n * (i + 1) + j + 1, n * i + j + 1)
        for i in range(n - 1)
        for j in range(n - 1)
        if (i, j) not in ((3, 4), (3, 5))
    ]
    tris = [t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))]
    g = n * n
    tet = np.array([[0, 0, 2], [1, 0, 2], [0, 1, 2], [0, 0, 3]], float) + [11, 0, 0]
    tris += [(g, g + 1, g + 2), (g, g + 3, g + 1), (g, g + 2, g + 3), (g + 1, g + 3, g + 2)]
    fin = np.array([[0, 0, 4], [1, 0, 4], [0.5, 1, 4], [0.5, -1, 4], [0.5, 0, 5]], float)
    tris += [(g + 4, g + 5, g + 6), (g + 5, g + 4, g + 7), (g + 5, g + 4, g + 8)]
    tris += [(0, n + 1, 1)]
    spare = np.array([[9, 9, 9], [-1, 2, 0], [3, -2, 1]], float)
    rest = np.concatenate([grid, tet, fin, spare])
    t = np.arange(8)[:, None, None]
    frames = rest[None] + 0.1 * np.sin(0.7 * t + rest[None, :, :1]) + 0.05 * t
    new = np.arange(len(rest))
    for i in range(1, n, 2):
        new[i * n : (i + 1) * n] = new[i * n : (i + 1) * n][::-1]
    new = np.where(new >= 5 * n, new + 2, new)  # grid rows 5.. and the rest move up 2
    new[-3:] = [5 * n, 5 * n + 1, len(rest) - 1]
    new[g : g + 9] = np.arange(g + 2, g + 11)
    perm = np.argsort(new)  # new index i holds old vertex perm[i]
    shuffle = np.random.default_rng(18).permutation(len(tris))
    return frames[:, perm].astype(np.float32), new[np.array(tris)[shuffle]].astype(np.int32)


def _with_unknown_chunk(data: bytes) -> bytes:
    """A file with an extra optional chunk of unknown type 200 that decoders must skip."""
    _, chunks = unpack(data)
    return pack(chunks + [Chunk(200, b"future optional data", required=False)])


ENCODED = {
    "tiny",
    "no_affine",
    "unknown_chunk",
    "rd_mesh",
    "rd_index",
    "rd_context",
    "faces_mixed",
    "faces_reorder",
    "faces_vertex_order",
}


def encoded() -> dict[str, bytes]:
    """The vectors that the encoder wrote (the 1.0 ones came from the 1.0 encoder, whose `kg`
    path was the fixed-precision search); frozen, written only when absent."""
    tiny, tiny_faces = _tiny()
    proc, proc_faces = jaxsimp.procedural_animation(n_frames=16, rings=6, segments=5, shear=0.1)
    mixed, mixed_faces = _mixed_mesh()
    sweep, sweep_faces = _sweep_mesh()
    return {
        "tiny": apca.encode(tiny, faces=tiny_faces, fps=30.0, bases=(1, 1, 1)),
        "no_affine": apca.encode(proc, affine=False, bases=(2, 0, 3), fps=24.0),
        "unknown_chunk": _with_unknown_chunk(apca.encode(tiny, bases=(0, 1, 0))),
        # 1.1: entropy codec 2 with mesh prediction (FACES required), and with Morton order.
        "rd_mesh": apca.encode(proc, faces=proc_faces, kg=0.5, metadata={"name": "tube"}),
        "rd_index": apca.encode(proc, kg=0.2, affine=False),
        # 1.2: entropy codec 3 (parent contexts), pinned: on a clip this small codec 2 is smaller.
        "rd_context": _pinned_codec(3, proc, faces=proc_faces, kg=0.2),
        # 1.3: FACES codec 2 (gate traversal, vertex order kept) and 3 (vertices renumbered).
        "faces_mixed": apca.encode(mixed, faces=mixed_faces, kg=1.0),
        "faces_reorder": apca.encode(mixed, faces=mixed_faces, kg=1.0, reorder=True),
        # 1.5: FACES codec 4 (vertex sweep, vertex order kept).
        "faces_vertex_order": apca.encode(sweep, faces=sweep_faces, kg=1.0),
    }


def _pinned_codec(entropy: int, frames, **options) -> bytes:
    saved, _search.CODECS = _search.CODECS, (entropy,)
    try:
        return apca.encode(frames, **options)
    finally:
        _search.CODECS = saved


# -- built vectors: fixed integer models, each aimed at one rule of the spec -------------------


def _ints(seed: int, n: int, lo: int, hi: int) -> np.ndarray:
    """n integers in [lo, hi] from a fixed 64-bit hash (SplitMix64): the same on every platform
    and NumPy version, unlike a NumPy generator's stream."""
    out, mask = [], (1 << 64) - 1
    x = (seed * 0x9E3779B97F4A7C15) & mask
    for _ in range(n):
        x = (x + 0x9E3779B97F4A7C15) & mask
        z = x
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        out.append(lo + (z ^ (z >> 31)) % (hi - lo + 1))
    return np.array(out, np.int64)


def _grid(rows: int, cols: int, first: int = 0) -> np.ndarray:
    """Triangles of a rows × cols vertex grid numbered row-major from `first`, 2 per cell."""
    v = first + np.arange(rows * cols).reshape(rows, cols)
    a, b, c, d = v[:-1, :-1].ravel(), v[:-1, 1:].ravel(), v[1:, :-1].ravel(), v[1:, 1:].ravel()
    return np.stack([np.stack([a, b, d], 1), np.stack([a, d, c], 1)], 1).reshape(-1, 3)


def _smooth(seed: int, k: int, uv: np.ndarray, amp: int, noise: int) -> np.ndarray:
    """k integer fields [k, V] over integer vertex coordinates uv [V, 2]: low-degree
    polynomials (what a predictor over the mesh predicts well) plus hashed noise."""
    u, v = uv[:, 0], uv[:, 1]
    c = _ints(seed, 6 * k, -amp, amp).reshape(k, 6)
    rows = [
        (c[i, 0] + c[i, 1] * u + c[i, 2] * v + c[i, 3] * u * v + c[i, 4] * u * u - c[i, 5] * v * v)
        // 8
        + _ints(seed + 1 + i, len(u), -noise, noise)
        for i in range(k)
    ]
    return np.array(rows, np.int64).reshape(k, len(u))


def _track(seed: int, n_frames: int) -> np.ndarray:
    """AFFINE codes [F, 12]: L_t − I (row-major) then u_t, a turn about z that grows with a
    uniform scale, plus hashed jitter (so the three AFFINE blocks hold different values)."""
    t = np.arange(n_frames, dtype=np.int64)
    q = np.zeros((n_frames, 12), np.int64)
    q[:, 0] = q[:, 4] = -3 * t * t + 40 * t
    q[:, 1], q[:, 3] = -150 * t, 150 * t
    q[:, 8] = 20 * t
    q[:, :9] += _ints(seed, 9 * n_frames, -2, 2).reshape(n_frames, 9)
    q[:, 9:] = np.stack([300 * t, -100 * t, 50 * t * (t % 3)], 1)
    q[:, 9:] += _ints(seed + 1, 3 * n_frames, -5, 5).reshape(n_frames, 3)
    return q


def _built_file(
    *,
    n_frames: int,
    q_mean: np.ndarray,
    q_bases,
    e,
    w_rows,
    q_coeffs,
    q_affine,
    steps: dict,
    faces,
    entropy: int,
    predict: int,
    w_mean: int,
    note: str,
    meta: dict | None = None,
) -> bytes:
    """A codec-2/3 file of the given integer codes through the format's own writers."""
    n_vertices = len(q_mean)
    levels = mesh_levels(faces, n_vertices) if predict == _container.PREDICT_MESH else None
    streams = pack_streams(
        q_mean,
        q_bases,
        [np.asarray(x, np.int64) for x in e],
        q_coeffs,
        q_affine,
        levels,
        w_mean,
        [np.asarray(x, np.int64) for x in w_rows],
        entropy=entropy,
    )
    envelope = Envelope(
        fps=25.0,
        n_faces=0 if faces is None else len(faces),
        faces=None if faces is None else encode_ints(face_chain(faces)),
        faces_required=predict == _container.PREDICT_MESH,
        meta=None if meta is None else msgpack.packb(meta, use_bin_type=True),
    )
    return file_bytes(
        envelope,
        streams=streams,
        n_frames=n_frames,
        n_vertices=n_vertices,
        ks=[len(b) for b in q_bases],
        affine=q_affine is not None,
        entropy=entropy,
        steps=steps,
        params={"vector": note},
        predict=predict,
        predict_w=w_mean,
    )


_STEPS = {
    "mean": 1 / 1000,  # not powers of two: the binary64 products of §5 round
    "bases": [1.0, 0.75, 1.0],
    "coeffs": [3e-7, 2.5e-7, 5e-7],
    "lin": 2.0**-12,
    "trans": 1 / 3000,
}


def _model(seed, n_frames, uv, ks, *, amp=600, noise=40, coeff=120, z_flat=False):
    """Integer mean, bases, exponents and coefficients of a smooth mesh-like clip."""
    n_vertices = len(uv)
    q_mean = np.stack(
        [
            uv[:, 0] * 997 + _ints(seed, n_vertices, -60, 60),
            uv[:, 1] * 1013 + _ints(seed + 1, n_vertices, -60, 60),
            np.full(n_vertices, 7)
            if z_flat
            else (uv[:, 0] * uv[:, 1]) * 151 + _ints(seed + 2, n_vertices, -30, 30),
        ],
        1,
    )
    q_bases = [_smooth(seed + 10 * (a + 1), k, uv, amp, noise) for a, k in enumerate(ks)]
    e = [8 * np.arange(k, dtype=np.int64) + 3 * a for a, k in enumerate(ks)]
    q_coeffs = [
        np.cumsum(_ints(seed + 100 + a, n_frames * k, -coeff, coeff).reshape(n_frames, k), 0)
        for a, k in enumerate(ks)
    ]
    return q_mean, q_bases, e, q_coeffs


def _mesh_clip(entropy: int) -> bytes:
    """One 5 × 6 grid with an affine track (codec 2 or 3), every extrapolation weight used."""
    uv = np.stack(np.divmod(np.arange(30), 6), 1)
    ks = (3, 2, 4)
    q_mean, q_bases, e, q_coeffs = _model(entropy, 12, uv, ks)
    return _built_file(
        n_frames=12,
        q_mean=q_mean,
        q_bases=q_bases,
        e=e,
        w_rows=[np.arange(k) % 5 for k in ks],
        q_coeffs=q_coeffs,
        q_affine=_track(entropy, 12),
        steps=_STEPS,
        faces=_grid(5, 6),
        entropy=entropy,
        predict=_container.PREDICT_MESH,
        w_mean=3,
        note=f"affine track under entropy codec {entropy}",
    )


def _components(entropy: int) -> bytes:
    """Three grids of 40 vertices whose indices interleave, and 4 vertices in no face (0, 9,
    22, 37): every component's lowest index and every lone vertex is a level-0 seed."""
    lone = [0, 9, 22, 37]
    rest = [i for i in range(40) if i not in lone]
    # Interleaved: vertex rest[j] belongs to grid j % 3 (each 12 vertices).
    sizes = ((3, 4), (2, 6), (4, 3))
    parts = [rest[g::3] for g in range(3)]
    uv = np.zeros((40, 2), np.int64)
    faces = []
    for g, ((r, c), ids) in enumerate(zip(sizes, parts)):
        ids = np.array(ids)
        uv[ids] = np.stack(np.divmod(np.arange(r * c), c), 1) + [0, 6 * g]
        faces.append(ids[_grid(r, c)])
    uv[lone] = [[5, 1], [5, 7], [6, 12], [7, 3]]
    ks = (4, 3, 3)
    q_mean, q_bases, e, q_coeffs = _model(20 + entropy, 8, uv, ks)
    return _built_file(
        n_frames=8,
        q_mean=q_mean,
        q_bases=q_bases,
        e=e,
        w_rows=[(np.arange(k) + a) % 5 for a, k in enumerate(ks)],
        q_coeffs=q_coeffs,
        q_affine=None,
        steps=dict(_STEPS, lin=0.0, trans=0.0),
        faces=np.concatenate(faces),
        entropy=entropy,
        predict=_container.PREDICT_MESH,
        w_mean=2,
        note=f"3 components and 4 vertices in no face, entropy codec {entropy}",
    )


def _morton_flat() -> bytes:
    """Codec 2 without faces (Morton order, §6.4) on a flat clip: every mean z code is 7 (a
    zero-extent axis) and k_z = 0. The x codes span [0, 3069], 3 codes per grid cell, so that
    vertices 3/4 (x 302, 301) share a cell under truncation but not under rounding, 6/7 (x 1535,
    1533) share one at ×1023 but not at ×1024, and 5/17 and 11/30 share their mean codes: each
    pair's order is the tie rule's (by index)."""
    n = 40
    q_mean = np.stack([_ints(31, n, 0, 3069), _ints(32, n, -1500, 1700), np.full(n, 7)], 1)
    q_mean[[0, 1], 0] = 0, 3069
    q_mean[[3, 4, 6, 7], 0] = 302, 301, 1535, 1533
    q_mean[4, 1], q_mean[7, 1] = q_mean[3, 1], q_mean[6, 1]
    q_mean[17], q_mean[30] = q_mean[5], q_mean[11]
    ks = (3, 2, 0)
    q_bases = [_ints(33 + a, k * n, -900, 900).reshape(k, n) for a, k in enumerate(ks)]
    q_coeffs = [
        np.cumsum(_ints(40 + a, 10 * k, -100, 100).reshape(10, k), 0) for a, k in enumerate(ks)
    ]
    return _built_file(
        n_frames=10,
        q_mean=q_mean,
        q_bases=q_bases,
        e=[np.array([0, 5, 13]), np.array([2, 8]), np.zeros(0, np.int64)],
        w_rows=[np.zeros(k, np.int64) for k in ks],
        q_coeffs=q_coeffs,
        q_affine=None,
        steps=dict(_STEPS, lin=0.0, trans=0.0),
        faces=None,
        entropy=2,
        predict=_container.PREDICT_INDEX,
        w_mean=0,
        note="Morton order with a zero-extent axis and tied vertices",
    )


def _escape(entropy: int) -> bytes:
    """Blocks and context rows with L > 16384 (their values are varints in the header area)
    beside ones with L ≤ 16384, and COEFFS columns whose largest difference is exactly 16384
    (ANS-coded) and 16385 (escaped)."""
    rows, cols = 4, 5
    uv = np.stack(np.divmod(np.arange(rows * cols), cols), 1)
    n, ks = rows * cols, (3, 2, 2)
    q_mean, q_bases, e, q_coeffs = _model(50 + entropy, 8, uv, ks)
    q_mean[:, 0] += _ints(60, n, -30000, 30000)  # mean x residuals escape, y and z do not
    q_bases[0][0] = _ints(61, n, -40000, 40000)  # one escaped basis row (context blocks/row)
    q_bases[1][1, 7] += 20000  # one escaped residual in a smooth row
    q_coeffs[0][:, 0] = np.cumsum([5, -16384, 30, 16384, -7, 2, 1, 0])
    q_coeffs[0][:, 1] = np.cumsum([5, -16385, 30, 100, -7, 2, 1, 0])
    mesh = entropy == 3
    return _built_file(
        n_frames=8,
        q_mean=q_mean,
        q_bases=q_bases,
        e=[x + 48 for x in e],
        w_rows=[np.arange(k) % 5 if mesh else np.zeros(k, np.int64) for k in ks],
        q_coeffs=q_coeffs,
        q_affine=_track(70 + entropy, 8),
        steps=dict(_STEPS, mean=2.0**-15),
        faces=_grid(rows, cols) if mesh else None,
        entropy=entropy,
        predict=_container.PREDICT_MESH if mesh else _container.PREDICT_INDEX,
        w_mean=1 if mesh else 0,
        note=f"escape branch, entropy codec {entropy}",
    )


def _all_chunks() -> bytes:
    """Every chunk a file may hold: HEAD, MEAN, an unknown optional chunk (type 200, between
    known ones), BASES, COEFFS, AFFINE, FACES with its required flag clear (codec 2 with
    `predict` 0 does not need it: chained codes, §6.4) and META."""
    uv = np.stack(np.divmod(np.arange(24), 6), 1)
    ks = (2, 2, 1)
    q_mean, q_bases, e, q_coeffs = _model(80, 6, uv, ks)
    data = _built_file(
        n_frames=6,
        q_mean=q_mean,
        q_bases=q_bases,
        e=e,
        w_rows=[np.zeros(k, np.int64) for k in ks],
        q_coeffs=q_coeffs,
        q_affine=_track(81, 6),
        steps=_STEPS,
        faces=_grid(4, 6),
        entropy=2,
        predict=_container.PREDICT_INDEX,
        w_mean=0,
        note="every optional chunk",
        meta={"name": "all chunks", "take": 2, "tags": ["a", "b"]},
    )
    minor, chunks = unpack(data)
    assert [c.type for c in chunks] == [1, 2, 3, 4, 5, 6, 7] and not chunks[5].required
    chunks.insert(2, Chunk(200, b"optional data of a future minor version", required=False))
    return pack(chunks, minor=minor)


def _skinned(
    *,
    n_frames: int,
    uv: np.ndarray,
    ks,
    n_bones: int,
    influences: int,
    bits: int,
    order: int,
    entropy: int,
    predict: int,
    affine: bool,
    seed: int,
    note: str,
    parents: tuple[int, ...] | None = None,
    hinges: bool = False,
    keys: int = 0,
) -> bytes:
    """A format-1.4 file (spec §6.7): a skin of hashed integer codes over a grid's model; with
    `parents` a 1.5 file whose JOINTS hold a hierarchy's local tracks (modified Rodrigues
    codes, 3 per bone and frame); with `hinges` too (HEAD.skin.tree 2) a hinge frame per bone,
    the turns mostly about its x axis; with `keys` (HEAD.skin.keys, 1.6) the tracks' codes at
    the key frames alone (§5.4), interpolated between them."""
    n_vertices = len(uv)
    q_mean, q_bases, e, q_coeffs = _model(seed, n_frames, uv, ks)
    f1, b, k = n_frames, n_bones, influences
    # Consecutive bones from a hashed first one; the last slot of some vertices weighs 0.
    indices = _ints(seed + 206, n_vertices, 0, b - k)[:, None] + np.arange(k)[None]
    raw = _ints(seed + 200, n_vertices * k, 0, 1 << bits).reshape(n_vertices, k)
    weights = np.zeros((n_vertices, k), np.int64)
    left = np.full(n_vertices, 1 << bits)
    for s in range(k - 1):
        weights[:, s] = np.minimum(raw[:, s] // (k - s), left)
        left -= weights[:, s]
    unused = _ints(seed + 201, n_vertices, 0, 2) == 0
    weights[unused, k - 2] += left[unused]
    weights[:, -1] = np.where(unused, 0, left)
    t = np.arange(f1)[:, None, None]
    turn = _ints(seed + 202, b * 3, -40, 40).reshape(1, b, 3)
    rotations = np.concatenate([np.full((f1, b, 1), 4000), turn * t], 2)
    rotations += _ints(seed + 203, f1 * b * 4, -3, 3).reshape(f1, b, 4)
    if parents is not None:  # local turns growing to ~0.2 rad (θ ≈ 4|p|, step 2^-12)
        rotations = turn * t + _ints(seed + 207, f1 * b * 3, -3, 3).reshape(f1, b, 3)
    frames = None
    if hinges:  # frames up to ~0.8 rad (θ ≈ 4|h| · 2^-12); one bone's is the identity
        frames = _ints(seed + 208, b * 3, -50, 50).reshape(b, 3)
        frames[1] = 0
        rotations[..., 1:] //= 8
    translations = _ints(seed + 204, b * 3, -50, 50).reshape(1, b, 3) * t
    translations += _ints(seed + 205, f1 * b * 3, -4, 4).reshape(f1, b, 3)
    pivots = np.stack([uv[:, 0].mean() * 997 + 0 * np.arange(b), 997 * np.arange(b), np.zeros(b)])
    pivots = np.rint(pivots.T).astype(np.int64)
    if keys:  # (1.6) the key frames' codes; hinge frames without an x code
        rotations, translations = (x[key_frames(f1, keys)] for x in (rotations, translations))
        if frames is not None:
            frames[:, 0] = 0
    coded = CodedSkin(
        indices.astype(np.int64),
        weights,
        rotations.astype(np.int64),
        translations.astype(np.int64),
        pivots,
        bits,
        2.0**-12,
        1 / 1000,
        order,
        None if parents is None else np.asarray(parents, np.int64),
        frames,
        keys=keys,
        frames=f1 if keys else 0,
    )
    levels = mesh_levels(_grid(*_shape_of(uv)), n_vertices) if predict else None
    w_rows = [
        np.full(kk, (a + 1) % 5, np.int64) if predict else np.zeros(kk, np.int64)
        for a, kk in enumerate(ks)
    ]
    streams = pack_streams(
        q_mean,
        q_bases,
        e,
        q_coeffs,
        _track(seed + 300, f1) if affine else None,
        levels,
        2 if predict else 0,
        w_rows,
        entropy=entropy,
    )
    streams.update(coded.payloads(entropy))
    faces = _grid(*_shape_of(uv))
    envelope = Envelope(
        fps=25.0,
        n_faces=len(faces),
        faces=encode_ints(face_chain(faces)),
        faces_required=predict == _container.PREDICT_MESH,
    )
    steps = dict(_STEPS) if affine else dict(_STEPS, lin=0.0, trans=0.0)
    return file_bytes(
        envelope,
        streams=streams,
        n_frames=n_frames,
        n_vertices=n_vertices,
        ks=list(ks),
        affine=affine,
        entropy=entropy,
        steps=steps,
        params={"vector": note},
        predict=predict,
        predict_w=2 if predict else 0,
        skin=coded.head(),
    )


def _shape_of(uv: np.ndarray) -> tuple[int, int]:
    return int(uv[:, 0].max()) + 1, int(uv[:, 1].max()) + 1


def built() -> dict[str, bytes]:
    """The vectors coded from fixed integer models (format 1.2 revision, spec §12; 1.4)."""
    grid = np.stack(np.divmod(np.arange(30), 6), 1)
    return {
        "affine_2": _mesh_clip(2),
        "affine_3": _mesh_clip(3),
        "components_2": _components(2),
        "components_3": _components(3),
        "morton_flat": _morton_flat(),
        "escape_2": _escape(2),
        "escape_3": _escape(3),
        "all_chunks": _all_chunks(),
        # 1.4: skinned, rest pose only (k = 0, no AFFINE), codec 2, index order, order 1 tracks
        "skin_rigid": _skinned(
            n_frames=5,
            uv=grid,
            ks=(0, 0, 0),
            n_bones=3,
            influences=2,
            bits=8,
            order=1,
            entropy=2,
            predict=_container.PREDICT_INDEX,
            affine=False,
            seed=400,
            note="skinned, rest pose only",
        ),
        # 1.4: skinned with corrective bases and an AFFINE after the skin, codec 3, order 2
        "skin_corrective": _skinned(
            n_frames=7,
            uv=grid,
            ks=(2, 1, 1),
            n_bones=4,
            influences=3,
            bits=12,
            order=2,
            entropy=3,
            predict=_container.PREDICT_MESH,
            affine=True,
            seed=500,
            note="skinned with corrective shapes and an affine track",
        ),
        # 1.5: a joint hierarchy (two chains from one root), local tracks, codec 3, order 2
        "skin_hierarchy": _skinned(
            n_frames=6,
            uv=grid,
            ks=(1, 0, 1),
            n_bones=5,
            influences=3,
            bits=10,
            order=2,
            entropy=3,
            predict=_container.PREDICT_MESH,
            affine=True,
            seed=600,
            note="skinned by a joint hierarchy",
            parents=(-1, 0, 1, 0, 3),
        ),
        "skin_hinges": _skinned(
            n_frames=7,
            uv=grid,
            ks=(0, 1, 0),
            n_bones=4,
            influences=2,
            bits=9,
            order=1,
            entropy=2,
            predict=_container.PREDICT_MESH,
            affine=False,
            seed=700,
            note="skinned by a hierarchy of hinges",
            parents=(-1, 0, 1, 1),
            hinges=True,
        ),
        # 1.6: keyframed local tracks (keys every 3 of 12 frames: 0, 3, 6, 9, 11, the last
        # interval shorter), hinge frames, order 3 along the keys, codec 3
        "skin_keys": _skinned(
            n_frames=12,
            uv=grid,
            ks=(1, 1, 0),
            n_bones=4,
            influences=3,
            bits=10,
            order=3,
            entropy=3,
            predict=_container.PREDICT_MESH,
            affine=True,
            seed=800,
            note="skinned by keyframed hierarchy tracks",
            parents=(-1, 0, 1, 0),
            hinges=True,
            keys=3,
        ),
    }


# -- expected output ---------------------------------------------------------------------------


def _round_to_float32(x: Fraction) -> np.float32:
    """The float32 nearest to the rational x, ties to even (float(x) then float32 could round
    twice)."""
    c = np.float32(float(x))
    candidates = [np.nextafter(c, np.float32(-np.inf)), c, np.nextafter(c, np.float32(np.inf))]
    return min(
        candidates,
        key=lambda f: (abs(Fraction(float(f)) - x), int(np.float32(f).view(np.uint32)) & 1),
    )


def exact_frames(rec) -> np.ndarray:
    """float32 [F, V, 3]: spec §5's P_t[v] = L_t (M[v] + Σ_i C[t, i] B[i, v]) + u_t evaluated
    exactly (rational arithmetic) over the record's binary64 model values, rounded once."""
    f, v = rec.n_frames, rec.n_vertices
    mean = [[Fraction(float(x)) for x in rec.mean[:, a]] for a in range(3)]
    bases = [[[Fraction(float(x)) for x in row] for row in rec.bases[a]] for a in range(3)]
    coeffs = [[[Fraction(float(x)) for x in row] for row in rec.coeffs[a]] for a in range(3)]
    out = np.empty((f, v, 3), np.float32)
    for t in range(f):
        a_t = [[Fraction(float(x)) for x in row] for row in rec.affine[t, :3]]
        bones = _exact_bones(rec.skin, t) if rec.skin is not None else None
        for j in range(v):
            y = [
                mean[a][j] + sum((c * b[j] for c, b in zip(coeffs[a][t], bases[a])), Fraction(0))
                for a in range(3)
            ]
            if bones is not None:  # spec §5.2: S_t(v) = Σ_k w (R y + τ), before A_t
                s = [Fraction(0)] * 3
                for bone, weight in zip(rec.skin.indices[j], rec.skin.weights[j]):
                    r, tau = bones[int(bone)]
                    w = Fraction(float(weight))
                    for a in range(3):
                        s[a] += w * (r[a][0] * y[0] + r[a][1] * y[1] + r[a][2] * y[2] + tau[a])
                y = s
            for a in range(3):
                row = a_t[a]
                out[t, j, a] = _round_to_float32(
                    row[0] * y[0] + row[1] * y[1] + row[2] * y[2] + row[3]
                )
    return out


def _exact_bones(skin, t: int):
    """Per bone (R, τ) of frame t in rational arithmetic: R(Q) with s = 2 / |Q|² exactly."""
    out = []
    for q, tau in zip(skin.rotations[t], skin.translations[t]):
        w, x, y, z = (Fraction(float(c)) for c in q)
        n = w * w + x * x + y * y + z * z
        s = 2 / n if n else Fraction(0)
        r = [
            [1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
            [s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)],
            [s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)],
        ]
        out.append((r, [Fraction(float(c)) for c in tau]))
    return out


def expected(data: bytes) -> dict[str, np.ndarray]:
    """The arrays of NAME.npz: exact frames and the dequantised model."""
    rec = apca.decode(data)
    return {
        "frames": exact_frames(rec),
        "mean": np.ascontiguousarray(rec.mean),  # .npy readers need not know Fortran order
        "affine": rec.affine,
        **{f"bases_{a}": rec.bases[i] for i, a in enumerate("xyz")},
        **{f"coeffs_{a}": rec.coeffs[i] for i, a in enumerate("xyz")},
        # since 1.3: the decoded triangle list, exactly (FACES codecs 2 and 3 fix its order)
        **({"faces": rec.faces} if apca.info(data)["faces_codec"] in (2, 3) else {}),
        # since 1.4: the dequantised skin (binary64, exact; indices int32)
        **(
            {}
            if rec.skin is None
            else {
                f"skin_{name}": np.ascontiguousarray(getattr(rec.skin, name))
                for name in ("indices", "weights", "rotations", "translations")
            }
        ),
        # since 1.5: a hierarchy's parents and pivots
        **(
            {}
            if rec.skin is None or rec.skin.parents is None
            else {"skin_parents": rec.skin.parents, "skin_pivots": rec.skin.pivots}
        ),
    }


def main(argv: list[str] | None = None) -> None:
    argparse.ArgumentParser(
        description="Write the conformance vectors of this format version that spec/vectors/ "
        "lacks (*.apca, *.npz, vectors.json); existing vectors are frozen and never rewritten."
    ).parse_args(argv)
    index = (
        json.loads((HERE / "vectors.json").read_text()) if (HERE / "vectors.json").exists() else {}
    )
    made = built()
    if not ENCODED <= index.keys():  # the encoder's vectors cost a search each
        made = {**encoded(), **made}
    for name, data in made.items():
        if name in index:
            continue  # frozen
        (HERE / f"{name}.apca").write_bytes(data)
        np.savez(HERE / f"{name}.npz", **expected(data))
        index[name] = {
            "file": f"{name}.apca",
            "bytes": len(data),
            "sha256": hashlib.sha256(data).hexdigest(),
            "version": f"{_container.MAJOR}.{unpack(data)[0]}",
            "preamble_hex": data[:20].hex(" "),
        }
    (HERE / "vectors.json").write_text(json.dumps(index, indent=2) + "\n")


if __name__ == "__main__":
    main()
