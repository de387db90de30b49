"""Peer codecs a user could pick instead of .apca, each with one quality knob, and the search
that finds each peer's cheapest file meeting a KG target.

Peers (issue "apca rate–distortion"):
- ``pca``: plain PCA of whole frames (Alexa & Müller 2000), 12-bit uniform quantisation + zstd.
- ``affine_pca``: the thesis method (Lee et al. 2007): per-frame affine normalisation, per-axis
  PCA, 12-bit quantisation + zstd, float32 affine track.
- ``delta_zstd``: per-frame uniform quantisation on the sequence's bounding box, temporal delta
  of the integers, zstd.
- ``meshopt``: the same integers' temporal deltas through meshoptimizer's vertex codec
  (the glTF EXT_meshopt_compression stage), then zstd as gltfpack users do.
- ``draco``: Draco (``DracoPy``) per frame with its connectivity, at its position quantisation.

Every peer is ``prepare(frames, faces) -> state`` and ``encode(state, knob) -> (n_bytes,
decoded float [F, V, 3])``; a larger knob means higher quality. ``cheapest(...)`` searches the
knob (integer bisection, or bisection on a log-scale continuous knob) for the fewest bytes at
KG ≤ target.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np
import zstandard

import jaxsimp

ZSTD_LEVEL = 19


def _zstd(*buffers: bytes) -> int:
    return len(zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(b"".join(buffers)))


def _q12(a: np.ndarray, axis: int | None) -> tuple[bytes, np.ndarray, int]:
    """12-bit uniform quantisation over each slice's range.

    Returns the bytes, the dequantised array and the range bytes.
    """
    lo = a.min(axis=axis, keepdims=axis is not None)
    hi = a.max(axis=axis, keepdims=axis is not None)
    span = np.where(hi > lo, hi - lo, 1.0)
    q = np.rint((a - lo) / span * 4095.0).astype(np.uint16)
    deq = lo + q * (span / 4095.0)
    return q.tobytes(), deq, 8 * np.size(lo)


@dataclasses.dataclass(frozen=True)
class Peer:
    name: str
    prepare: Callable[[np.ndarray, np.ndarray | None], Any]
    encode: Callable[[Any, float], tuple[int, np.ndarray]]
    knob: tuple[float, float]  # search range
    integer: bool


# ---- plain PCA (Alexa & Müller 2000) -----------------------------------------------------


def _pca_prepare(frames, faces):
    mean, coeff, vt, _ = _axis_pca(frames.reshape(frames.shape[0], -1).astype(np.float64))
    return dict(shape=frames.shape, mean=mean, coeff=coeff, vt=vt)


def _pca_encode(st, k):
    k = int(min(k, st["vt"].shape[0]))
    mb, mean, mr = _q12(st["mean"], None)
    bb, b, br = _q12(st["vt"][:k], 1)
    cb, c, cr = _q12(st["coeff"][:, :k], 0)
    n = _zstd(mb, bb, cb) + mr + br + cr + 8
    return n, (mean + c @ b).reshape(st["shape"])


# ---- thesis: affine + per-axis PCA ----------------------------------------------------------


def affine_track(frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form least-squares affine maps from the mean shape to each frame.

    Returns (A float64 [F, 3, 4], normalised frames Y [F, V, 3]) with X_t ≈ [Y_t 1] A_tᵀ.
    """
    x = frames.astype(np.float64)
    ref = x.mean(0)
    h = np.concatenate([ref, np.ones((ref.shape[0], 1))], 1)  # V×4
    a = np.linalg.solve(h.T @ h, h.T @ x.transpose(1, 0, 2).reshape(ref.shape[0], -1))
    a = a.reshape(4, -1, 3).transpose(1, 2, 0)  # F×3×4
    lin, t = a[:, :, :3], a[:, :, 3]
    y = np.einsum("fij,fvj->fvi", np.linalg.inv(lin), x - t[:, None, :])
    return a, y


def _axis_pca(y):
    mean = y.mean(0)
    yc = y - mean
    w, u = np.linalg.eigh(yc @ yc.T)
    order = np.argsort(w)[::-1]
    w, u = np.clip(w[order], 0, None), u[:, order]
    s = np.sqrt(w)
    keep = s > (s[0] * 1e-9 if s[0] > 0 else np.inf)
    return mean, u[:, keep] * s[keep], (u[:, keep].T @ yc) / s[keep, None], w[keep]


def _thesis_prepare(frames, faces, affine=True):
    if affine:
        a, y = affine_track(frames)
    else:
        a, y = None, frames.astype(np.float64)
    return dict(shape=frames.shape, a=a, axes=[_axis_pca(y[:, :, i]) for i in range(3)])


def _thesis_encode(st, log_tau):
    # The knob keeps every eigencomponent above tau on any axis (the thesis' automatic rule
    # by residual energy, with one threshold shared by the axes).
    tau = 10.0 ** (-log_tau)
    total = sum(ax[3].sum() for ax in st["axes"]) or 1.0
    n, parts, y = 8, [], []
    for mean, coeff, vt, w in st["axes"]:
        k = int(np.sum(w > tau * total))
        mb, m, mr = _q12(mean, None)
        bb, b, br = _q12(vt[:k], 1)
        cb, c, cr = _q12(coeff[:, :k], 0)
        parts += [mb, bb, cb]
        n += mr + br + cr + 1
        y.append(m + c @ b)
    y = np.stack(y, -1)
    if st["a"] is None:
        return n + _zstd(*parts), y
    a32 = st["a"].astype(np.float32)
    x = np.einsum("fij,fvj->fvi", a32[:, :, :3].astype(np.float64), y) + a32[:, None, :, 3]
    return n + _zstd(*parts, a32.tobytes()), x


# ---- quantised temporal deltas: zstd, meshoptimizer, and Draco per frame ---------------------


def _grid_prepare(frames, faces):
    x = frames.astype(np.float64)
    lo = x.reshape(-1, 3).min(0)
    return dict(x=x, lo=lo, diag=jaxsimp.bbox_diagonal(frames), faces=faces)


def _grid(st, bits):
    step = st["diag"] / 2.0**bits
    q = np.rint((st["x"] - st["lo"]) / step).astype(np.int64)
    return q, st["lo"] + q * step


def _delta_encode(st, bits):
    q, deq = _grid(st, bits)
    d = np.diff(q, axis=0, prepend=0)
    z = (d << 1) ^ (d >> 63)  # zigzag
    dt = np.uint16 if z.max() < 2**16 else np.uint32
    # Plane-major order (axis, vertex, frame) puts each coordinate's small deltas together.
    planes = np.ascontiguousarray(z.transpose(2, 1, 0)).astype(dt)
    return _zstd(planes.tobytes()) + 32, deq


def _meshopt_encode(st, bits):
    import meshoptimizer

    q, deq = _grid(st, bits)
    d = np.diff(q, axis=0, prepend=0).astype(np.int32)
    blobs = [meshoptimizer.encode_vertex_buffer(np.ascontiguousarray(f)) for f in d]
    raw = b"".join(blobs)
    return min(len(raw), _zstd(raw)) + 32, deq


def _draco_encode(st, bits):
    import DracoPy
    from scipy.spatial import cKDTree

    x, faces = st["x"], st["faces"]
    n, out = 0, np.empty_like(x)
    for t, frame in enumerate(x.astype(np.float32)):
        blob = DracoPy.encode(frame, faces, quantization_bits=int(bits), compression_level=7)
        n += len(blob)
        pts = np.asarray(DracoPy.decode(blob).points, dtype=np.float64)
        # Draco renumbers and merges vertices: pair each input vertex with its decoded point.
        out[t] = pts[cKDTree(pts).query(frame)[1]]
    return n, out


PEERS = (
    Peer("pca", _pca_prepare, _pca_encode, (1, 400), True),
    Peer("affine_pca", _thesis_prepare, _thesis_encode, (1.0, 12.0), False),
    Peer(
        "axis_pca",
        lambda f, t: _thesis_prepare(f, t, affine=False),
        _thesis_encode,
        (1.0, 12.0),
        False,
    ),
    Peer("delta_zstd", _grid_prepare, _delta_encode, (4.0, 24.0), False),
    Peer("meshopt", _grid_prepare, _meshopt_encode, (4.0, 24.0), False),
    Peer("draco", _grid_prepare, _draco_encode, (4, 20), True),
)


def cheapest(
    peer: Peer, state: Any, frames: np.ndarray, target_kg: float, *, iters: int = 14
) -> tuple[int, float, float] | None:
    """(bytes, kg, knob) of the smallest setting with KG ≤ target, or None when out of reach."""

    memo = state.setdefault("_memo", {}) if isinstance(state, dict) else {}

    def kg(knob):
        # The same knob recurs across targets; peers such as zstd-19 on big clips are slow.
        if knob not in memo:
            n, dec = peer.encode(state, knob)
            memo[knob] = (n, jaxsimp.kg_error(frames, dec))
        return memo[knob]

    # Continuous knobs are searched on a grid of 1/16 so that the targets share evaluations.
    scale = 1 if peer.integer else 16
    lo, hi = int(peer.knob[0] * scale), int(peer.knob[1] * scale)
    if peer.integer:
        hi = int(min(hi, _max_int_knob(peer, state)))
    n_hi, kg_hi = kg(hi / scale)
    if kg_hi > target_kg:
        return None
    best = (n_hi, kg_hi, hi / scale)
    for _ in range(iters):
        if hi - lo <= 1:
            break
        mid = (lo + hi) // 2
        n, e = kg(mid / scale)
        if e <= target_kg:
            hi, best = mid, min(best, (n, e, mid / scale))
        else:
            lo = mid
    if lo == int(peer.knob[0] * scale):
        n, e = kg(lo / scale)
        if e <= target_kg:
            best = min(best, (n, e, lo / scale))
    return best


def _max_int_knob(peer, state):
    if peer.name == "pca":
        return state["vt"].shape[0]
    return peer.knob[1]
