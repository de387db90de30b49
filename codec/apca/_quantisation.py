"""The lossy stage's exact formulas (spec/apca.md §5) and the integer predictors (§6).

Quantise: q = rint(x / Δ) (round half to even); dequantise: x̂ = q · Δ in float64.
Predictors run on the integers, so encoder and decoder stay in lock-step (no drift).
"""

from __future__ import annotations

import numpy as np

_QMAX = 2**31 - 1


def quantise(x: np.ndarray, step: float, *, what: str) -> np.ndarray:
    """int64 codes of `x` on the uniform grid of spacing `step` (> 0)."""
    if not (np.isfinite(step) and step > 0):
        raise ValueError(f"{what}: quantisation step must be a positive finite number, got {step}")
    q = np.rint(np.asarray(x, dtype=np.float64) / step)
    if q.size and np.abs(q).max() > _QMAX:
        raise ValueError(
            f"{what}: step {step:g} too small for values up to {np.abs(x).max():g} (codes exceed int32)"
        )
    return q.astype(np.int64)


def dequantise(q: np.ndarray, step: float) -> np.ndarray:
    return np.asarray(q, dtype=np.float64) * float(step)


def delta(q: np.ndarray) -> np.ndarray:
    """Residuals of the previous-value predictor along axis 0 (the first row predicted by 0)."""
    return np.diff(q, axis=0, prepend=np.zeros_like(q[:1])) if len(q) else q


def undelta(r: np.ndarray) -> np.ndarray:
    return np.cumsum(r, axis=0) if len(r) else r
