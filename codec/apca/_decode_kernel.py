"""Per-frame affine and interleave of the decoded axis planes, as one compiled loop (numba).

The decoder's GEMMs give three contiguous planes Y_a [F, V] (axis a of the normalised frames);
the output is interleaved [F, V, 3] with X_t = A_t Y_t + b_t applied per vertex. In NumPy the
strided interleave and the 3 × 3 mix take several passes over memory and cost more than the
GEMMs; this loop reads each plane value once and writes each output once, in float32 (the
output is float32; figures in benchmarks/results/decode.txt), and reports whether every output
is finite: the decoder's overflow check, which was one more pass over the output. A skinned
record's frames go through `skin`: per vertex the blended bone matrix Σ_k w_k [R|τ]_b, then one
3 × 4 product, in one pass (in NumPy the gather of K matrices per vertex and frame cost 27× the
GEMMs). `decode_frames` imports this module on first use, so `import apca` does not pay numba's
import (compiled code is cached on disk after the first run).
"""

from __future__ import annotations

import numba
import numpy as np

_F32_MAX = float(np.finfo(np.float32).max)


@numba.njit(cache=True, nogil=True)
def _plain(planes, f0, out):
    # ok: every output is finite (|x| ≤ the largest float32 fails for ±inf and NaN), the
    # caller's overflow check, taken here instead of in another pass over the output.
    ok = True
    big = np.float32(_F32_MAX)
    for f in range(out.shape[0]):
        for j in range(out.shape[1]):
            x0, x1, x2 = planes[0, f0 + f, j], planes[1, f0 + f, j], planes[2, f0 + f, j]
            out[f, j, 0] = x0
            out[f, j, 1] = x1
            out[f, j, 2] = x2
            ok &= (abs(x0) <= big) & (abs(x1) <= big) & (abs(x2) <= big)
    return ok


@numba.njit(cache=True, nogil=True)
def _mixed(planes, f0, a, out):
    ok = True  # as in _plain
    big = np.float32(_F32_MAX)
    for f in range(out.shape[0]):
        m = a[f]
        m00, m01, m02, m03 = m[0, 0], m[0, 1], m[0, 2], m[0, 3]
        m10, m11, m12, m13 = m[1, 0], m[1, 1], m[1, 2], m[1, 3]
        m20, m21, m22, m23 = m[2, 0], m[2, 1], m[2, 2], m[2, 3]
        for j in range(out.shape[1]):
            y0, y1, y2 = planes[0, f0 + f, j], planes[1, f0 + f, j], planes[2, f0 + f, j]
            x0 = m00 * y0 + m01 * y1 + m02 * y2 + m03
            x1 = m10 * y0 + m11 * y1 + m12 * y2 + m13
            x2 = m20 * y0 + m21 * y1 + m22 * y2 + m23
            out[f, j, 0] = x0
            out[f, j, 1] = x1
            out[f, j, 2] = x2
            ok &= (abs(x0) <= big) & (abs(x1) <= big) & (abs(x2) <= big)
    return ok


def interleave(planes: np.ndarray, f0: int, affine: np.ndarray | None, out: np.ndarray) -> bool:
    """out float32 [n, V, 3] ← planes float32 [3, ≥ f0 + n, V] from row f0, through affine
    [n, 3|4, 4] if given; whether every output value is finite."""
    if affine is None:
        return bool(_plain(planes, f0, out))
    return bool(_mixed(planes, f0, np.ascontiguousarray(affine[:, :3, :], dtype=np.float32), out))


@numba.njit(cache=True, nogil=True)
def _skin(block, weights, indices, m):
    for f in range(block.shape[0]):
        mf = m[f]
        for j in range(block.shape[1]):
            a00 = a01 = a02 = a03 = np.float32(0.0)
            a10 = a11 = a12 = a13 = np.float32(0.0)
            a20 = a21 = a22 = a23 = np.float32(0.0)
            for q in range(weights.shape[1]):
                w = weights[j, q]
                b = mf[indices[j, q]]
                a00 += w * b[0, 0]
                a01 += w * b[0, 1]
                a02 += w * b[0, 2]
                a03 += w * b[0, 3]
                a10 += w * b[1, 0]
                a11 += w * b[1, 1]
                a12 += w * b[1, 2]
                a13 += w * b[1, 3]
                a20 += w * b[2, 0]
                a21 += w * b[2, 1]
                a22 += w * b[2, 2]
                a23 += w * b[2, 3]
            y0, y1, y2 = block[f, j, 0], block[f, j, 1], block[f, j, 2]
            block[f, j, 0] = a00 * y0 + a01 * y1 + a02 * y2 + a03
            block[f, j, 1] = a10 * y0 + a11 * y1 + a12 * y2 + a13
            block[f, j, 2] = a20 * y0 + a21 * y1 + a22 * y2 + a23


def skin(block: np.ndarray, weights: np.ndarray, indices: np.ndarray, m: np.ndarray) -> None:
    """block float32 [n, V, 3] skinned in place: weights float32 [V, K], indices [V, K], m float32
    [n, B, 3, 4] the bones' [R|τ] per frame."""
    _skin(block, weights, np.ascontiguousarray(indices, dtype=np.int64), m)


@numba.njit(cache=True, nogil=True)
def scale_rows(q, scale, out):
    """out[i, j] = float(q[i, j]) · scale[i] for int64 codes q [k, V], float64 out [k, V]; out
    may be q's own memory viewed as float64 (each value is read before it is overwritten): the
    decoder dequantises its basis codes in place, since fresh pages cost more than the products
    on some machines. The same binary64 product as NumPy's q · scale[:, None]."""
    for i in range(q.shape[0]):
        for j in range(q.shape[1]):
            out[i, j] = np.float64(q[i, j]) * scale[i]
