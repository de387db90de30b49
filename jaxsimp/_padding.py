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


def pad_stack(
    arrays, *, shape: tuple[int, ...] | None = None, mask_ndim: int | None = None, fill_value=0
) -> tuple[np.ndarray, np.ndarray]:
    """Arrays of equal rank but different sizes, padded at the end of each axis and stacked,
    with a mask of the real entries: one static shape for `jax.vmap` and one compile per shape.

    Args:
        arrays: a non-empty sequence of B arrays of one rank n and one dtype kind, e.g. clips
            of frames [F_b, V_b, 3].
        shape: the padded shape, each axis at least the largest size given (default: the
            largest), e.g. a fixed (F, V, 3) so that every batch has the same shape.
        mask_ndim: how many leading axes the mask covers, 0..n (default n), e.g. 2 for frames:
            a mask [B, F, V] (the xyz axis is never padded).
        fill_value: the value of the padding, e.g. 0.

    Returns:
        (stacked [B, *shape] with the arrays' common dtype, mask bool [B, *shape[:mask_ndim]],
        True on real entries).
    """
    items = [np.asarray(a) for a in arrays]
    if not items:
        raise ValueError("arrays must hold at least one array, got an empty sequence")
    ndim = items[0].ndim
    if any(a.ndim != ndim for a in items):
        raise ValueError(f"arrays must share one rank, got ranks {sorted({a.ndim for a in items})}")
    largest = tuple(max(a.shape[i] for a in items) for i in range(ndim))
    shape = largest if shape is None else tuple(int(n) for n in shape)
    if len(shape) != ndim or any(s < m for s, m in zip(shape, largest)):
        raise ValueError(f"shape must have {ndim} axes each >= {largest}, got {shape}")
    mask_ndim = ndim if mask_ndim is None else mask_ndim
    if not 0 <= mask_ndim <= ndim:
        raise ValueError(f"mask_ndim must be in [0, {ndim}], got {mask_ndim}")
    dtype = np.result_type(*items)
    out = np.full((len(items), *shape), fill_value, dtype)
    mask = np.zeros((len(items), *shape[:mask_ndim]), bool)
    for b, a in enumerate(items):
        out[(b, *(slice(0, n) for n in a.shape))] = a
        mask[(b, *(slice(0, n) for n in a.shape[:mask_ndim]))] = True
    return out, mask
