"""The encoder's `refine` tool: the analysis re-fitted by world-space least squares.

The rate–distortion search (`_search`) quantises a model whose parts are closed forms fitted
one after the other: the similarity track (Umeyama 1991), then the mean and the per-axis PCA in
the frames it normalises. Here, at the basis counts the search chose, the track (now a full
affine map), the mean, the bases and the coefficients are refined jointly to lower the
decoder's world-space error (`jaxsimp.internal.refine_pca`: Gauss–Newton with truncated CG,
optimistix + lineax), and the analysis is rebuilt from the result: the refined track and mean,
and per axis the singular triplets of the data inside the refined basis subspace followed by
those of the rest. The search then runs again on it (quantisation in the loop: every candidate
step quantises the refined parts and refits the coefficients against the quantised bases), and
the file keeps whichever plan costs less (`search_target`). The format is unchanged: only the
stored numbers move.

based on: Lee, Kao, Tseng, Jong & Lin, "3D Animation Compression Using Affine Transformation
Matrix and Principal Component Analysis", IEICE Trans. Inf. & Syst. E90-D(7), 2007;
Nocedal & Wright, "Numerical Optimization", 2nd ed., Springer 2006, ch. 10 (Gauss–Newton).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._analysis import Analysis, canonical_signs, leading_svd, normalise, stable_track

REFINE_STEPS = 4  # Gauss–Newton steps (measured: benchmarks/results/refine.txt)
CG_STEPS = 8  # CG iterations per step


def refined_analysis(an: Analysis, frames: np.ndarray, ks) -> Analysis | None:
    """`an` with its track, mean and singular triplets re-fitted at `ks` bases per axis to the
    float64 frames [F, V, 3] it analyses; None without a track (`an.affine` None), where the
    refined track has no stable inverse, or where the refinement did not lower the float
    model's error."""
    from jaxsimp.internal import refine_pca

    if an.affine is None:
        return None
    x = np.asarray(frames, np.float64)
    f = len(x)
    ks = [min(int(k), len(s)) for k, (s, _) in zip(ks, an.svd)]
    track = an.affine
    y = normalise(x, track)
    bases = [an.svd[a][1][: ks[a]] for a in range(3)]
    coeffs = [(y[:, :, a] - an.mean[:, a]) @ bases[a].T for a in range(3)]
    # Centred, unit-RMS-spread coordinates: the solve runs in float32.
    centre = x.reshape(-1, 3).mean(0)
    scale = an.denom / np.sqrt(x.size) or 1.0
    lin = track[:, :, :3]
    shift = (np.einsum("fij,j->fi", lin, centre) + track[:, :, 3] - centre) / scale
    affine = np.zeros((f, 4, 4))
    affine[:, :3, :3], affine[:, :3, 3], affine[:, 3, 3] = lin, shift, 1.0
    out = refine_pca(
        ((x - centre) / scale).astype(np.float32),
        ((an.mean - centre) / scale).astype(np.float32),
        tuple(b.astype(np.float32) for b in bases),
        tuple((c / scale).astype(np.float32) for c in coeffs),
        affine.astype(np.float32),
        max_steps=REFINE_STEPS,
        cg_steps=CG_STEPS,
    )
    if not float(out.loss_end) < float(out.loss_start):
        return None
    a = np.asarray(out.affine, np.float64)
    lin = a[:, :3, :3]
    new_track = np.concatenate(
        [lin, (centre - lin @ centre + scale * a[:, :3, 3])[:, :, None]], axis=2
    )
    if not stable_track(new_track):
        return None
    mean = centre + scale * np.asarray(out.mean, np.float64)
    y = normalise(x, new_track)
    svd = tuple(
        _triplets(y[:, :, i] - mean[:, i], np.asarray(out.bases[i], np.float64)) for i in range(3)
    )
    return dataclasses.replace(an, affine=new_track, mean=mean, svd=svd, track="refined")


def _triplets(d: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(σ, Vᵀ) of d [F, V]: the SVD of its projection on the row space of `basis` [k, V],
    then that of the remainder, together sorted by decreasing σ."""
    if len(basis):
        q = np.linalg.qr(basis.T)[0].T  # orthonormal rows spanning the refined bases
        inside = d @ q.T
        u, s1, wt = np.linalg.svd(inside, full_matrices=False)
        vt1 = wt @ q
        s2, vt2 = leading_svd(d - inside @ q)
    else:
        s1, vt1 = np.zeros(0), np.zeros((0, d.shape[1]))
        s2, vt2 = leading_svd(d)
    s = np.concatenate([s1, s2])
    vt = np.concatenate([vt1, vt2])
    order = np.argsort(-s, kind="stable")
    keep = s[order] > max(float(s.max(initial=0.0)) * 1e-10, 1e-300)
    return s[order][keep], canonical_signs(vt[order][keep].copy())
