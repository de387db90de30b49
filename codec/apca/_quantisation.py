"""The lossy stage's exact formulas (spec/apca.md §5): integer codes <-> model arrays.

Quantise: q = rint(x / Δ) (round half to even); dequantise: x̂ = q · Δ in float64. Codec 1
(§5) uses one step per array and the previous-value predictor along axis 0 (`delta`); codecs
2 and 3 (§5.1) scale each basis row by 2^(−e/8) and code the track as L_t − I and u_t
(`dequantise_model`). Both directions run on integers, so encoder and decoder stay in
lock-step (no drift).
"""

from __future__ import annotations

import numpy as np

_QMAX = 2**31 - 1
E_SCALE = 8.0  # basis row step 2^(−e/8) · steps.bases[a] (spec §5.1)


def quantise(x: np.ndarray, step: float, *, what: str) -> np.ndarray:
    """int64 codes of `x` on the uniform grid of spacing `step` (> 0)."""
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"{what}: quantisation step must be a positive finite number, got {step}")
    q = np.rint(np.asarray(x, dtype=np.float64) / step)
    if q.size and np.abs(q).max() > _QMAX:
        raise ValueError(
            f"{what}: step {step:g} too small for values up to {np.abs(x).max():g} (codes exceed "
            "int32)"
        )
    return q.astype(np.int64)


def dequantise(q: np.ndarray, step: float) -> np.ndarray:
    return np.asarray(q, dtype=np.float64) * float(step)


def delta(q: np.ndarray) -> np.ndarray:
    """Residuals of the previous-value predictor along axis 0 (the first row predicted by 0)."""
    return np.diff(q, axis=0, prepend=np.zeros_like(q[:1])) if len(q) else q


def undelta(r: np.ndarray) -> np.ndarray:
    return np.cumsum(r, axis=0) if len(r) else r


def dequantise_model(q_mean, q_bases, e_sigma, q_coeffs, q_affine, steps, *, scaled=None):
    """Model arrays of spec/apca.md §5.1: (mean, bases, coeffs, affine [F, 4, 4] or None).
    scaled: a function (codes [k, V], row steps [k]) → codes · steps[:, None] for the bases
    (the decoder's writes over its codes); NumPy's product by default."""
    mean = q_mean * float(steps["mean"])
    bases = tuple(
        (scaled or _times_rows)(q, basis_steps(steps, a, e))
        for a, (q, e) in enumerate(zip(q_bases, e_sigma))
    )
    coeffs = tuple(q * float(steps["coeffs"][a]) for a, q in enumerate(q_coeffs))
    affine = None if q_affine is None else dequantise_affine(q_affine, steps)
    return mean, bases, coeffs, affine


def dequantise_affine(q_affine: np.ndarray, steps) -> np.ndarray:
    """A_t [F, 4, 4]: L_t = I + q[:, :9] · steps.lin (row-major), u_t = q[:, 9:] · steps.trans."""
    f = len(q_affine)
    affine = np.zeros((f, 4, 4))
    affine[:, :3, :3] = np.eye(3) + (q_affine[:, :9] * float(steps["lin"])).reshape(f, 3, 3)
    affine[:, :3, 3] = q_affine[:, 9:] * float(steps["trans"])
    affine[:, 3, 3] = 1.0
    return affine


def basis_steps(steps, a: int, e) -> np.ndarray:
    """The row steps float64 [k] of axis a's basis: steps.bases[a] · 2^(−e/8) (spec §5.1)."""
    return float(steps["bases"][a]) * 2.0 ** (-np.asarray(e, np.float64) / E_SCALE)


def _times_rows(q: np.ndarray, row_steps: np.ndarray) -> np.ndarray:
    return q * row_steps[:, None]
