"""Rate-aware basis rows: each σ-scaled row refitted to be cheaper for the mesh predictor.

The coder stores each basis row as its residuals under the spatial predictor of spec §6.4
(`_prediction`): r = R_w b with, for a vertex of level ≥ 1, π1 = A b (the mean of its parents),
π2 = A A₁ b (A₁: A with the identity on the seeds) and R_w = I − A − (w/4)(A − A A₁), the
float form of the decoder's integer prediction (seeds: no residual). Before quantisation, in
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

import weakref

import numpy as np

from ._prediction import Levels

EPSILON = 0.25  # code steps²: below it a residual is treated as |r| = 0.5 (it rounds to 0)
# Conjugate-gradient steps (the system is I plus a term of norm ≤ ~16 c): 3, 4 and 6 gave
# files within 0.2 % of each other on the shared clips.
CG_STEPS = 4
CHUNK = 64  # rows refitted together

_OPERATORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _operators(levels: Levels) -> tuple:
    """(A, A₁, Aᵀ, A₁ᵀ, mask): the parents' mean A [V, V] (no rows for the seeds), A₁ = A plus
    the identity on the seeds, and the 0/1 mask [V] of the vertices with a residual."""
    if levels not in _OPERATORS:
        import scipy.sparse as sp

        v = levels.order.size
        n = np.diff(levels.ptr)
        a = sp.csr_matrix(
            (
                np.repeat(1.0 / np.maximum(n, 1), n),
                (np.repeat(levels.order, n), levels.index),
            ),
            shape=(v, v),
        )
        seeds = levels.order[: levels.bounds[1]]
        mask = np.ones(v)
        mask[seeds] = 0.0
        a1 = (a + sp.csr_matrix((np.ones(seeds.size), (seeds, seeds)), shape=(v, v))).tocsr()
        _OPERATORS[levels] = (a, a1, a.T.tocsr(), a1.T.tocsr(), mask)
    return _OPERATORS[levels]


def prediction_residual(b: np.ndarray, levels: Levels, w: np.ndarray) -> np.ndarray:
    """R_w b: the float mesh-prediction residuals [V, k] (vertex order, 0 on the seeds) of the
    fields b [V, k], column i predicted with extrapolation weight w[i] quarters."""
    a, a1, _, _, mask = _operators(levels)
    ab = a @ b
    return (b - ab - (np.asarray(w, np.float64) / 4.0) * (ab - a @ (a1 @ b))) * mask[:, None]


def _residual_transpose(y: np.ndarray, levels: Levels, w: np.ndarray) -> np.ndarray:
    _, _, at, a1t, mask = _operators(levels)
    y = y * mask[:, None]
    aty = at @ y
    return y - aty - (np.asarray(w, np.float64) / 4.0) * (aty - a1t @ (at @ y))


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
    b0 = np.ascontiguousarray(t.T, dtype=np.float64)
    r0 = prediction_residual(b0, levels, w)
    weight = strength / np.maximum(r0 * r0, EPSILON)

    def normal(x):
        return x + _residual_transpose(weight * prediction_residual(x, levels, w), levels, w)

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
