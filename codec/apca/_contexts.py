"""Basis rows of entropy codec 3 (format 1.2): contexts from the parents already decoded.

A basis residual is large where its parents' residuals in the same row are large (detail is
local), and it tends to share the sign of their sum (the parents' rounded mean lags the field).
So each residual r of a level-ℓ vertex v is coded with a model chosen by the class of
t = a(v) + 2 · max |r(parent)|, a(v) the decayed activity of the earlier rows at v (as in codec
2), after multiplying it by σ(v) = −1 if the parents' residuals sum below 0, else +1; codec 3's
sign-skewed models then learn the sign (a few percent fewer basis bytes than codec 2's
activity-only contexts; figures in benchmarks/results/rd_notes.txt).

Parents are decoded a level earlier, so the decoder walks each row level by level; within a
level the symbols are ordered by class, then position (spec/apca.md §6.5).
"""

from __future__ import annotations

import numpy as np

from . import _prediction
from ._rans import MAX_MAGNITUDE, BlockReader, BlockWriter

EDGES = np.array([1, 2, 4, 7, 11, 17, 28])  # class of t: the number of edges ≤ t (0..7)
N_CLASSES = len(EDGES) + 1


def parent_table(levels: _prediction.Levels) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's parents, compressed by rows: (start int64 [V + 1], index int64 [start[V]]),
    vertex v's parents index[start[v]:start[v + 1]]; a vertex without parents (level 0) lists
    the zero pad V. O(V + edges) memory: a table padded to the most parents is V² on a fan."""
    v = levels.order.size
    rows, cols = [], []
    b = levels.bounds
    for ell, m in enumerate(levels.parents, start=1):
        coo = m.tocoo()
        rows.append(levels.order[b[ell] : b[ell + 1]][coo.row])
        cols.append(coo.col)
    rows = np.concatenate(rows) if rows else np.zeros(0, np.int64)
    cols = np.concatenate(cols) if cols else np.zeros(0, np.int64)
    lone = np.flatnonzero(np.bincount(rows, minlength=v) == 0)
    rows, cols = np.r_[rows, lone], np.r_[cols, np.full(lone.size, v)].astype(np.int64)
    srt = np.lexsort((cols, rows))
    start = np.r_[0, np.cumsum(np.bincount(rows, minlength=v))].astype(np.int64)
    return start, cols[srt]


def row_contexts(rv: np.ndarray, activity: np.ndarray, table: tuple[np.ndarray, np.ndarray]):
    """(class, sign) of every vertex from the residual row rv [V + 1] (rv[V] = 0 pads), the
    activity int64 [V] and `parent_table`'s (start, index)."""
    start, index = table
    pr = rv[index]
    top = np.maximum.reduceat(np.abs(pr), start[:-1])
    total = np.add.reduceat(pr, start[:-1])
    return np.searchsorted(EDGES, activity + 2 * top, side="right"), np.where(total < 0, -1, 1)


def write_row(
    writer: BlockWriter,
    r: np.ndarray,
    activity: np.ndarray,
    levels: _prediction.Levels,
    table: tuple[np.ndarray, np.ndarray],
) -> None:
    """Code one basis row: residuals r int64 [V] in level order, activity int64 [V] by vertex."""
    v = r.size
    rv = np.zeros(v + 1, np.int64)
    rv[levels.order] = r
    top = int(np.abs(r).max(initial=0))
    writer.varint(top)
    if top > MAX_MAGNITUDE:
        writer.raw(r)
    if not top or top > MAX_MAGNITUDE:
        return
    cls, sign = row_contexts(rv, activity, table)
    sym = rv[:v] * sign
    models = [writer.model(sym[cls == c]) for c in range(N_CLASSES)]
    # Symbols in decoding order: by level, then class, then position.
    level = np.repeat(np.arange(levels.bounds.size - 1), np.diff(levels.bounds))
    key = (level * N_CLASSES + cls[levels.order]) * v + np.arange(v)
    srt = np.argsort(key)
    group = key[srt] // v
    cuts = np.flatnonzero(np.diff(group)) + 1
    for run, g in zip(np.split(srt, cuts), group[np.r_[0, cuts]]):
        model = models[int(g) % N_CLASSES]
        if model is not None:  # an all-zero class has no model and no symbols
            writer.push(sym[levels.order[run]], *model)


def level_plan(
    levels: _prediction.Levels, table: tuple[np.ndarray, np.ndarray]
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per level: its vertices and their parents compressed by rows (start [n + 1], index), the
    same for every basis row."""
    start, index = table
    b = levels.bounds
    out = []
    for ell in range(b.size - 1):
        verts = levels.order[b[ell] : b[ell + 1]]
        lens = start[verts + 1] - start[verts]
        ptr = np.r_[0, np.cumsum(lens)].astype(np.int64)
        at = np.repeat(start[verts] - ptr[:-1], lens) + np.arange(ptr[-1])
        out.append((verts, ptr, index[at]))
    return out


def read_row(
    reader: BlockReader,
    activity: np.ndarray,
    levels: _prediction.Levels,
    plan: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> np.ndarray:
    """Inverse of `write_row`: the residuals int64 [V] in level order (plan: `level_plan`)."""
    order = np.concatenate([verts for verts, _, _ in plan]).astype(np.int64)
    lens = np.concatenate([np.diff(p) for _, p, _ in plan])
    flat = _prediction.Levels(
        order,
        levels.bounds,
        np.r_[0, np.cumsum(lens)].astype(np.int64),
        np.concatenate([q for _, _, q in plan]).astype(np.int64),
    )
    return read_rows(reader, 1, np.array(activity, np.int64), flat)[0]


def read_rows(
    reader: BlockReader,
    k: int,
    activity: np.ndarray,
    levels: _prediction.Levels,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """k consecutive context rows [k, V] (level order) in one compiled call; activity int64 [V]
    by vertex is updated after each row (a ← ⌊a/2⌋ + |r|), as `write_row`'s callers do.
    With out (int64 [V, k]), the rows are written into it and returned as its view out.T (the
    layout `_prediction.spatial_reconstruct_levels` reconstructs in place)."""
    from ._rans_kernel import read_bases3

    rows = np.empty((int(k), levels.order.size), np.int64) if out is None else out.T
    reader.run(
        read_bases3,
        int(k),
        levels.order,
        levels.bounds,
        levels.ptr,
        levels.index,
        EDGES,
        activity,
        rows,
    )
    return rows
