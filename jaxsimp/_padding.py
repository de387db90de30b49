"""Padded sizes for jitted kernels: every distinct array shape costs a compile (about a
second here), so data-dependent sizes are rounded up to a few fixed steps per octave."""

from __future__ import annotations

import numpy as np

_STEPS_LOG2 = 3  # 8 steps per octave: at most 12.5 % padding
_MIN_LOG2 = 10  # sizes below 1024 share one shape


def bucket(n: int, *, steps_log2: int = _STEPS_LOG2) -> int:
    """Smallest size ≥ n on the grid of k·2^(⌊log2 n⌋ − steps_log2) (and ≥ 1024); e.g.
    steps_log2=0 gives powers of two, for loops whose sizes shrink every iteration."""
    step = 1 << max(_MIN_LOG2, n.bit_length() - 1 - steps_log2)
    return max(1 << _MIN_LOG2, -(-n // step) * step)


def pad_rows(a: np.ndarray, size: int) -> np.ndarray:
    """`a` with zero rows appended up to `size` rows (zeros are valid indices, too)."""
    a = np.asarray(a)
    return np.pad(a, [(0, size - a.shape[0])] + [(0, 0)] * (a.ndim - 1))


CHUNK = 1 << 17  # rows per call of a per-point kernel: bounds its temporaries (~100 MB)


def map_rows(fn, rows: np.ndarray) -> tuple[np.ndarray, ...]:
    """fn(at) over `rows` in fixed-size blocks (int32, padded by repeating row 0); the
    outputs (a tuple of arrays with a leading row axis) are concatenated and trimmed."""
    rows = np.asarray(rows, dtype=np.int32)
    n = rows.shape[0]
    size = min(CHUNK, bucket(max(n, 1)))
    parts = []
    for start in range(0, n, size):
        block = rows[start : start + size]
        out = fn(pad_rows(block, size))
        parts.append(tuple(np.asarray(a)[: block.shape[0]] for a in out))
    return tuple(np.concatenate(p) for p in zip(*parts))
