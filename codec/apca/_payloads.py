"""Chunk payloads of entropy codecs 2 and 3 (formats 1.1, 1.2): integer codes <-> ANS blocks.

Block order per chunk (spec/apca.md §6.3, §6.4); "level order" is `_prediction.mesh_levels` over
FACES when HEAD.predict is 1, "index order" uses the previous vertex (predict 0):
- MEAN, per axis: predict 1: [level-0 codes], [residuals of the other vertices in level order,
  extrapolation weight HEAD.predict_w];
  predict 0: [code of vertex 0], [first differences along the vertex index].
- BASES, per axis: [e_{a,0..k_a−1}], [w_{a,0..k_a−1}], then per row i its V residuals (level
  order, extrapolation weight w_{a,i}; predict 0: first differences along the Morton order of
  the decoded mean shape) split into 5 context blocks by the activity of the earlier rows at
  each position.
- COEFFS, per axis and column i: [F first differences along time].
- AFFINE: [12 codes of frame 0], [9·(F−1) differences of L − I], [3·(F−1) differences of u].
Entropy codec 3 (1.2, mesh levels only) has the same blocks with sign-skewed models, except
that each basis row is one context row of `_contexts` (§6.5).
"""

from __future__ import annotations

import numpy as np

from . import _contexts, _prediction
from ._errors import ApcaFormatError
from ._rans import BlockReader, BlockWriter, decode_blocks, encode_blocks


def pack_streams(
    q_mean,
    q_bases,
    e_sigma,
    q_coeffs,
    q_affine,
    levels: _prediction.Levels | None,
    w_mean: int,
    w_rows,
    *,
    entropy: int = 2,
) -> dict[str, bytes]:
    """Payloads of MEAN, BASES, COEFFS and (when q_affine is not None) AFFINE in entropy codec
    2 or 3 (3 needs mesh levels); w_mean and the per-axis per-row w_rows are the extrapolation
    weights of mesh prediction in quarters."""
    skew = entropy == 3
    out = {"MEAN": encode_blocks(mean_blocks(q_mean, levels, w_mean), skew=skew)}
    if skew:
        out["BASES"] = context_bases(q_bases, e_sigma, w_rows, q_mean, levels)
    else:
        out["BASES"] = encode_blocks(
            [
                b
                for qb, e, wr in zip(q_bases, e_sigma, w_rows)
                for b in basis_blocks(qb, e, wr, q_mean, levels)
            ]
        )
    out["COEFFS"] = encode_blocks(
        [c for qc in q_coeffs for c in _prediction.delta_residual(qc).T], skew=skew
    )
    if q_affine is not None:
        d = _prediction.delta_residual(q_affine)
        out["AFFINE"] = encode_blocks([q_affine[0], d[1:, :9], d[1:, 9:]], skew=skew)
    return out


def context_bases(q_bases, e_sigma, w_rows, q_mean, levels: _prediction.Levels) -> bytes:
    """BASES of entropy codec 3: per axis [e], [w], then each row as a context row."""
    writer, table = BlockWriter(skew=True), _contexts.parent_table(levels)
    for qb, e, wr in zip(q_bases, e_sigma, w_rows):
        writer.block(e)
        writer.block(np.asarray(wr, np.int64))
        activity = np.zeros(len(q_mean), np.int64)
        for row in basis_residuals(qb, q_mean, levels, wr):
            _contexts.write_row(writer, row, activity, levels, table)
            activity[levels.order] = (activity[levels.order] >> 1) + np.abs(row)
    return writer.finish()


ACTIVITY_EDGES = np.array([1, 3, 8, 20])  # context classes of the decayed |residual| activity


def _classes(activity: np.ndarray) -> np.ndarray:
    return np.searchsorted(ACTIVITY_EDGES, activity, side="right")


def basis_residuals(qb, q_mean, levels, w_rows) -> np.ndarray:
    """Predicted basis codes [k, V], columns in coding order (level or Morton order); row i
    extrapolates by w_rows[i] quarters (mesh levels only)."""
    if levels is None:
        return _prediction.delta_residual(qb[:, _prediction.morton_order(q_mean)], axis=1)
    r = np.zeros(qb.shape, np.int64)
    for w in np.unique(w_rows):
        rows = np.asarray(w_rows) == w
        r[rows] = _prediction.spatial_residual(qb[rows].T, levels, int(w)).T
    return r


def basis_blocks(qb, e, w_rows, q_mean, levels):
    """[e], [w_rows], then per basis row its residuals split into 5 context blocks by the
    activity of the rows before it at the same position: a ← ⌊a/2⌋ + |r| (a = 0 before row 0)."""
    out = [e, np.asarray(w_rows, np.int64)]
    activity = np.zeros(len(q_mean), np.int64)
    for row in basis_residuals(qb, q_mean, levels, w_rows):
        c = _classes(activity)
        out += [row[c == k] for k in range(len(ACTIVITY_EDGES) + 1)]
        activity = (activity >> 1) + np.abs(row)
    return out


def _read_bases(reader, k: int, V: int) -> np.ndarray:
    from ._rans_kernel import read_bases2

    rows = np.zeros((k, V), np.int64)
    reader.run(read_bases2, k, V, ACTIVITY_EDGES, rows)
    return rows


def _read_context_bases(reader, k: int, levels: _prediction.Levels, out=None) -> np.ndarray:
    return _contexts.read_rows(reader, k, np.zeros(levels.order.size, np.int64), levels, out)


def mean_blocks(q_mean, levels, w):
    if levels is not None:
        r = _prediction.spatial_residual(q_mean, levels, w)
        n0 = int(levels.bounds[1])
        return [b for a in range(3) for b in (r[:n0, a], r[n0:, a])]
    d = _prediction.delta_residual(q_mean)
    return [b for a in range(3) for b in (d[:1, a], d[1:, a])]


def unpack_streams(
    payloads: dict[str, tuple[bytes, int]],
    *,
    F: int,
    V: int,
    ks,
    affine: bool,
    levels: _prediction.Levels | None,
    w_mean: int = 0,
    entropy: int = 2,
):
    """Inverse of `pack_streams`: (q_mean [V, 3], q_bases, e_sigma, q_coeffs, q_affine or None)."""
    skew = entropy == 3
    n0 = int(levels.bounds[1]) if levels is not None else 1
    payload, at = payloads["MEAN"]
    mb = decode_blocks(payload, [n0, V - n0] * 3, what="MEAN", offset=at, skew=skew)
    r = np.stack([np.concatenate(mb[2 * a : 2 * a + 2]) for a in range(3)], 1)
    q_mean = (
        _prediction.spatial_reconstruct(r, levels, w_mean)
        if levels is not None
        else _prediction.delta_reconstruct(r)
    )
    payload, at = payloads["BASES"]
    q_bases, e_sigma, _ = unpack_bases(payload, at, ks=ks, q_mean=q_mean, levels=levels, skew=skew)
    payload, at = payloads["COEFFS"]
    cb = decode_blocks(payload, [F] * sum(ks), what="COEFFS", offset=at, skew=skew)
    split = np.cumsum([0, *ks])
    q_coeffs = [
        _prediction.delta_reconstruct(np.stack(cb[split[a] : split[a + 1]], 1))
        if ks[a]
        else np.zeros((F, 0), np.int64)
        for a in range(3)
    ]
    q_affine = None
    if affine:
        payload, at = payloads["AFFINE"]
        ab = decode_blocks(
            payload, [12, 9 * (F - 1), 3 * (F - 1)], what="AFFINE", offset=at, skew=skew
        )
        d = np.concatenate(
            [ab[0][None], np.concatenate([ab[1].reshape(F - 1, 9), ab[2].reshape(F - 1, 3)], 1)]
        )
        q_affine = _prediction.delta_reconstruct(d)
    return q_mean, q_bases, e_sigma, q_coeffs, q_affine


def unpack_bases(payload: bytes, at: int, *, ks, q_mean, levels, skew: bool):
    """The BASES payload: (q_bases, e_sigma, w_rows), per axis [k, V], [k], [k]."""
    V = len(q_mean)
    reader = BlockReader(payload, what="BASES", offset=at, skew=skew)
    order = None if levels is not None else _prediction.morton_order(q_mean)
    q_bases, e_sigma, weights = [], [], []
    # Codec 3's rows are read transposed into one buffer that every axis reuses, and
    # reconstructed there (fresh pages cost more than the reconstruction on some machines).
    transposed = skew and levels is not None
    if transposed:
        room = V * max(ks, default=0)
        buffer, scratch = np.empty(room, np.int64), np.empty(room, np.int64)
    for k in ks:
        e_sigma.append(reader.read(k))
        w_rows = reader.read(k)
        weights.append(w_rows)
        if w_rows.size and (w_rows.min() < 0 or w_rows.max() > 4):
            raise ApcaFormatError(
                f"BASES: extrapolation weights must lie in [0, 4], got [{w_rows.min()}, "
                f"{w_rows.max()}]",
                offset=at,
            )
        if transposed:
            q = buffer[: V * k].reshape(V, k)
            _read_context_bases(reader, k, levels, q)
            q_bases.append(
                _prediction.spatial_reconstruct_levels(q, levels, w_rows, scratch=scratch)
            )
            continue
        rows = _read_context_bases(reader, k, levels) if skew else _read_bases(reader, k, V)
        if levels is not None:
            qb = _prediction.spatial_reconstruct_rows(rows, levels, w_rows)
        else:
            qb = np.empty_like(rows)
            qb[:, order] = _prediction.delta_reconstruct(rows, axis=1)
        q_bases.append(qb)
    reader.finish()
    return q_bases, e_sigma, weights


def face_chain(faces: np.ndarray) -> np.ndarray:
    """FACES codes of entropy codec 2: (a_t − a_{t−1}, b_t − a_t, c_t − b_t), a_{−1} = 0.

    Meshes list neighbouring triangles together, so the differences repeat and zstd (codec 1)
    codes them in fewer bytes than the raw indices."""
    f = np.asarray(faces, dtype=np.int64)
    return np.stack([np.diff(f[:, 0], prepend=0), f[:, 1] - f[:, 0], f[:, 2] - f[:, 1]], 1)


def face_unchain(codes: np.ndarray) -> np.ndarray:
    a = np.cumsum(codes[:, 0])
    b = a + codes[:, 1]
    return np.stack([a, b, b + codes[:, 2]], 1)
