"""Unique integer keys by one sort.

NumPy 2.4's `np.unique` takes integer arrays through a hash table and then sorts; on the
edge keys of a contraction round (575k int64 keys) that cost 0.42 s against 0.018 s for a
sort and a neighbour comparison, and `np.unique(..., axis=0)` on rows is slower still.
"""

from __future__ import annotations

import numpy as np


def unique_keys(
    keys: np.ndarray,
    *,
    return_inverse: bool = False,
    return_counts: bool = False,
    in_place: bool = False,
) -> np.ndarray | tuple[np.ndarray, ...]:
    """As `np.unique(keys, return_inverse=, return_counts=)` for a 1-D integer array.

    in_place: without inverse or counts, sort `keys` itself (a temporary the caller drops)
    instead of a copy: one array less at the peak, e.g. 128 MB for 16 million int64 keys.
    """
    keys = np.asarray(keys).ravel()
    if not (return_inverse or return_counts):
        s = keys if in_place else np.sort(keys)
        if in_place:
            s.sort()
        return s[np.r_[True, s[1:] != s[:-1]]] if len(s) else s
    order = np.argsort(keys, kind="stable")
    s = keys[order]
    first = np.r_[True, s[1:] != s[:-1]] if len(s) else np.zeros(0, bool)
    out: list[np.ndarray] = [s[first]]
    if return_inverse:
        inverse = np.empty(len(keys), dtype=np.int64)
        inverse[order] = np.cumsum(first) - 1
        out.append(inverse)
    if return_counts:
        out.append(np.diff(np.r_[np.flatnonzero(first), len(s)]))
    return tuple(out)


def row_keys(rows: np.ndarray, n: int) -> np.ndarray | None:
    """One int64 key per row of non-negative integers < n (base-n digits), or None when the
    keys would overflow int64."""
    rows = np.asarray(rows, dtype=np.int64)
    if float(n) ** rows.shape[1] >= 2.0**63:
        return None
    key = np.zeros(len(rows), dtype=np.int64)
    for col in rows.T:
        key = key * n + col
    return key
