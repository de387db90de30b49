"""Rate-aware basis rows: each σ-scaled row refitted to be cheaper for the mesh predictor.

The coder stores each basis row as its residuals under the spatial predictor of spec §6.4
(`_prediction`): r = R_w b = b − π1 − (w/4)(π1 − π2) for a vertex of level ≥ 1, π1 the mean
of its parents' values (a seed's own value), π2 the mean of its parents' π1: the float form of
the decoder's integer prediction (seeds: no residual; R_w and its adjoint are compiled,
`_prediction_kernel.float_residual` and `float_normal`). Before quantisation, in
code units (a step of 1), a row b₀ becomes

    b = argmin ‖b − b₀‖² + Σ_v W_v (R_w b)_v²,   W_v = c / max((R_w b₀)_v², ε),

one reweighted least-squares step towards the log-rate penalty Σ_v log((R_w b)_v² + ε) (the
bits of a residual grow with its log magnitude): residuals that are small already are pulled
hardest towards zero, and a vertex's parents move with it, which rounding one residual at a
time (`_search._rdoq_rows`) cannot do. The added error is bounded by the penalty of b₀,
‖b − b₀‖² ≤ c · (number of non-seed vertices); the search refits the coefficients to the
quantised rows and meets its target with it counted, so the strength c is a rate–distortion
choice (`_search.REFIT`, benchmarks/results/ratebases.txt).

based on: Silverman, "Smoothed functional principal components analysis by choice of norm",
Annals of Statistics 24(1), 1996 (a roughness penalty on the components);
Chartrand & Yin, "Iteratively reweighted algorithms for compressive sensing", ICASSP 2008
(the reweighted quadratic majoriser of a log penalty).
"""

from __future__ import annotations

import numpy as np

from ._prediction import Levels

EPSILON = 0.25  # code steps²: below it a residual is treated as |r| = 0.5 (it rounds to 0)
# Conjugate-gradient steps (the system is I plus a term of norm ≤ ~16 c): 3, 4 and 6 gave
# files within 0.2 % of each other on the shared clips.
CG_STEPS = 4
CHUNK = 64  # rows refitted together


def prediction_residual(b: np.ndarray, levels: Levels, w: np.ndarray) -> np.ndarray:
    """R_w b: the float mesh-prediction residuals [V, k] (vertex order, 0 on the seeds) of the
    fields b [V, k], column i predicted with extrapolation weight w[i] quarters."""
    from ._prediction_kernel import float_residual

    w4 = np.asarray(w, np.float64).reshape(-1) / 4.0
    x = np.ascontiguousarray(b, dtype=np.float64)
    return float_residual(x, w4, levels.order, levels.bounds, levels.ptr, levels.index)


def refit_rows(t: np.ndarray, levels: Levels, w: np.ndarray, *, strength: float) -> np.ndarray:
    """The rows t [k, V] (code units) refitted to cheaper mesh-prediction residuals: the
    minimiser of ‖b − t‖² + Σ W (R_w b)² with W = strength / max((R_w t)², EPSILON), by CG_STEPS
    conjugate-gradient steps from t (each lowers the objective); row i is predicted with
    extrapolation weight w[i] quarters. Returns float64 [k, V]."""
    if strength < 0:
        raise ValueError(f"strength must be ≥ 0, got {strength!r}")
    if strength == 0 or t.size == 0:
        return np.array(t, dtype=np.float64)
    w = np.asarray(w, np.float64)
    # Rows are independent: in chunks, so that the ~8 work arrays stay small beside the rows.
    return np.concatenate(
        [
            _refit_chunk(t[i : i + CHUNK], levels, w[i : i + CHUNK], strength)
            for i in range(0, len(t), CHUNK)
        ]
    )


def _refit_chunk(t, levels, w, strength):
    from ._prediction_kernel import float_normal

    b0 = np.ascontiguousarray(t.T, dtype=np.float64)
    w4 = w / 4.0
    r0 = prediction_residual(b0, levels, w)
    weight = strength / np.maximum(r0 * r0, EPSILON)
    graph = (levels.order, levels.bounds, levels.ptr, levels.index)

    def normal(x):
        return float_normal(np.ascontiguousarray(x), weight, w4, *graph)

    # Column-wise CG on the normal equations (I + Rᵀ W R) b = b₀, started at b₀.
    x = b0.copy()
    r = b0 - normal(x)
    p = r.copy()
    rs = np.einsum("vk,vk->k", r, r)
    for _ in range(CG_STEPS):
        ap = normal(p)
        curv = np.einsum("vk,vk->k", p, ap)
        alpha = np.divide(rs, curv, out=np.zeros_like(rs), where=curv > 0)
        x += alpha * p
        r -= alpha * ap
        rn = np.einsum("vk,vk->k", r, r)
        p = r + np.divide(rn, rs, out=np.zeros_like(rn), where=rs > 0) * p
        rs = rn
    return x.T
