"""Rate–distortion encoder policy of format 1.1 (issue "apca rate–distortion").

Model per axis a (thesis ch. 5, Lee et al. 2007): Y_a = M_a + Σ_i c_{a,i} B_{a,i} in the frames
normalised by a per-frame track A_t (none, or a similarity fit: Umeyama 1991). With the SVD
Y_a − M_a = U Σ Vᵀ both factors are quantised σ-scaled:
- bases: codes rint(σ_i V_i / Δ_b), dequantised with the row step 2^(−e_i/8), e_i = rint(8 log2(σ_i/Δ_b)),
  so a row holds σ_i/Δ_b levels; rows that quantise to all zeros are dropped, so k follows from
  the step (k = 0 is allowed);
- coefficients: refit by least squares to the dequantised bases (closed loop), one step Δ_c;
- mean shape: step Δ_c/√F, because its error is paid in every frame;
- track: L_t − I and u_t with steps α·Δ_c/r and α·Δ_c (r the reference's RMS radius).
Measured on the shared sequences: Δ_b = Δ_c beat ratios 0.5–8, mean steps Δ_c·{0.5, 2, 4}/√F,
a dead zone on the codes, per-axis steps (±15 %), and the full affine track (which lost 9–67 %).
With faces, the basis codes are chosen in the decoder's prediction loop with a dead zone of
0.1 step on the residual (what is entropy-coded): 1–5 % fewer bytes at the same KG on horse,
cow, dance and chicken (0.15 ties, 0.2 loses). The search finds the largest Δ_c that
meets the target; the rate is the empirical entropy of the predicted integers, the distortion the
exact error of the decoder's reconstruction; the file is then coded for real (``_payloads``).
Every use of the frames after the analysis is a sweep over blocks of frames (``Analysis.blocks``):
the coefficient refit and the error of a candidate step are computed block by block, so the
same search runs over an array in memory and over a stream of chunks (``_streaming``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator

import numpy as np

import jaxsimp

from . import _payloads, _prediction

AFFINE_ALPHA = 0.02
RESIDUAL_DEADZONE = 0.1  # of a step, on the mesh-predicted basis residuals
DEFAULT_KG = 0.5  # target KG error (percent) when no target is given
CODECS = (2, 3)  # entropy codecs tried with mesh levels (the conformance vectors pin one)
# Frames per block of every sweep over the input: blocks start at multiples of it, so that the
# arithmetic (and so the file) does not depend on how a streamed input is chunked.
_BLOCK = 32


Blocks = Callable[[], Iterator[tuple[int, np.ndarray]]]


@dataclasses.dataclass(frozen=True, eq=False)
class Analysis:
    """Everything the search reuses across step sizes."""

    blocks: Blocks  # a fresh sweep over the input: (first frame, float64 [b, V, 3]) in frame order
    n_frames: int
    n_vertices: int
    diag: float  # bounding-box diagonal of all frames
    affine: np.ndarray | None  # float64 [F, 3, 4] unquantised
    radius: float
    mean: np.ndarray  # [V, 3]
    svd: tuple  # per axis (s [r], Vt [r, V]): the leading singular triplets of Y_a − M_a
    levels: _prediction.Levels | None
    denom: float  # ‖X − E(X)‖_F
    track: str | None
    truncated: tuple = (False, False, False)  # per axis: svd holds only the leading triplets


@dataclasses.dataclass(frozen=True)
class Error:
    """Distortion of one quantisation against the input."""

    sse: float  # Σ over frames and vertices of ‖x̂ − x‖²
    max_sq: float  # the largest ‖x̂_v − x_v‖² of any vertex in any frame


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """Integers and steps of one encode (what the file stores)."""

    steps: dict
    q_mean: np.ndarray  # int64 [V, 3]
    q_bases: tuple  # per axis int64 [k, V]
    e_sigma: tuple  # per axis int64 [k]
    q_coeffs: tuple  # per axis int64 [F, k]
    q_affine: np.ndarray | None  # int64 [F, 12]


def analyse(frames: np.ndarray, faces: np.ndarray | None, *, affine: str | None) -> Analysis | None:
    """PCA of the frames normalised by the track `affine`: None, "similarity" (rotation, uniform
    scale, translation: Umeyama 1991) or "full" (least-squares affine, thesis §5.4); None when
    the track has no stable inverse (a flat or collapsing shape)."""
    x = np.asarray(frames, dtype=np.float64)
    f, v, _ = x.shape
    ref = x.mean(0)
    fits = {None: lambda x, ref: None, "similarity": fit_similarity, "full": _fit_affine}
    a = fits[affine](x, ref)
    if affine and not stable_track(a):
        return None
    y = normalise(x, a) if affine else x
    mean = y.mean(0)
    svd = tuple(_svd(y[:, :, i] - mean[:, i]) for i in range(3))
    del y
    blocks = array_blocks(x)
    diag = jaxsimp.bbox_diagonal(x) or 1.0
    denom = kg_denominator(sum(frame_spread(b) for _, b in blocks()), x.shape, diag)
    levels = _prediction.mesh_levels(faces, v) if faces is not None else None
    return Analysis(blocks, f, v, diag, a, ref_radius(ref), mean, svd, levels, denom, affine)


def array_blocks(x: np.ndarray) -> Blocks:
    """The sweeps over an in-memory float64 [F, V, 3] array: views, no copies."""
    return lambda: ((s, x[s : s + _BLOCK]) for s in range(0, len(x), _BLOCK))


def stable_track(a: np.ndarray | None) -> bool:
    return a is not None and bool(np.isfinite(a).all() and np.linalg.cond(a[:, :, :3]).max() < 1e6)


def ref_radius(ref: np.ndarray) -> float:
    """RMS radius of the reference shape [V, 3] about its centroid (1 when it is a point)."""
    return float(np.sqrt(((ref - ref.mean(0)) ** 2).sum(1).mean())) or 1.0


def frame_spread(block: np.ndarray) -> float:
    """Σ ‖x_v − x̄‖² of a block of frames [b, V, 3] about each frame's centroid (KG's denominator)."""
    c = block - block.mean(1, keepdims=True)
    return float(np.vdot(c, c))


def kg_denominator(spread: float, shape, diag: float) -> float:
    """‖X − E(X)‖ from the summed spread; a static clip has 0: aim then at 1e-6 of the diagonal
    per vertex instead."""
    f, v, _ = shape
    return max(float(np.sqrt(spread)), 1e-6 * diag * np.sqrt(f * v))


def _axis_plane(x, a, inv, i):
    """Axis i of a block of normalised frames, [b, V] (x itself without a track): row i of
    inv = L_t⁻¹ [b, 3, 3] gives y_i = (x − t) · inv_i."""
    if a is None:
        return x[:, :, i].copy()
    return np.einsum("fvj,fj->fv", x - a[:, None, :, 3], inv[:, i, :])


def fit_similarity(x, ref):
    """Per-frame s·R, t minimising ‖X_t − (s R ref + t)‖ (Umeyama 1991), as [F, 3, 4]."""
    c = ref.mean(0)
    r0 = ref - c
    xc = x.mean(1)
    # Σ_v r0_v (x_v − x̄)ᵀ without the centred [F, V, 3] copy.
    u, sv, vt = np.linalg.svd(
        np.einsum("vi,fvj->fji", r0, x) - r0.sum(0)[None, None, :] * xc[:, :, None]
    )
    d = np.ones((len(x), 3))
    d[:, 2] = np.sign(np.linalg.det(u @ vt))
    lin = (
        u
        @ (d[:, :, None] * vt)
        * ((sv * d).sum(1) / max(float((r0**2).sum()), 1e-300))[:, None, None]
    )
    return np.concatenate([lin, (xc - lin @ c)[:, :, None]], 2)


def _fit_affine(x, ref):
    c = ref.mean(0)
    h = np.concatenate([ref - c, np.ones((ref.shape[0], 1))], 1)
    sol = np.linalg.lstsq(h.T @ h, np.einsum("vi,fvj->ifj", h, x).reshape(4, -1), rcond=None)[0]
    sol = sol.reshape(4, x.shape[0], 3).transpose(1, 0, 2)  # F×4×3
    lin = sol[:, :3, :].transpose(0, 2, 1)
    trans = sol[:, 3, :] - lin @ c
    return np.concatenate([lin, trans[:, :, None]], 2)


def normalise(x, a):
    """Y_t = (X_t − t_t) L_t⁻ᵀ (row-vector form), one 3×3 inverse per frame; in blocks of frames,
    so that the output is the only [F, V, 3] array made."""
    inv_t = np.linalg.inv(a[:, :, :3]).transpose(0, 2, 1)
    out = np.empty(x.shape)
    for s in range(0, len(x), _BLOCK):
        np.matmul(
            x[s : s + _BLOCK] - a[s : s + _BLOCK, None, :, 3],
            inv_t[s : s + _BLOCK],
            out=out[s : s + _BLOCK],
        )
    return out


def canonical_signs(vt: np.ndarray) -> np.ndarray:
    """Vᵀ [r, V] with each row's largest-magnitude entry positive (in place): singular vectors
    have no sign of their own, and the file should not depend on which one LAPACK returns."""
    if vt.size:
        peak = np.abs(vt).argmax(1)
        vt *= np.where(vt[np.arange(len(vt)), peak] < 0, -1.0, 1.0)[:, None]
    return vt


def _svd(yc):
    """(σ [r], Vᵀ [r, V]) of yc [F, V], singular values below 1e-10 σ_max dropped."""
    f, v = yc.shape
    if f <= v:
        w, u = np.linalg.eigh(yc @ yc.T)
        w, u = w[::-1], u[:, ::-1]
        s = np.sqrt(np.clip(w, 0, None))
        keep = s > max(s[0] * 1e-10, 1e-300) if s.size else s > 0
        u, s = u[:, keep], s[keep]
        vt = u.T @ yc
        vt /= s[:, None]
        return s, canonical_signs(vt)
    else:
        u, s, vt = np.linalg.svd(yc, full_matrices=False)
        keep = s > max(s[0] * 1e-10, 1e-300) if s.size else s > 0
        return s[keep], canonical_signs(vt[keep])


def quantise(
    an: Analysis, *, step: float, ratio: float = 1.0, mean_ratio: float = 1.0
) -> tuple[Plan, Error]:
    """Quantise at coefficient step `step`, basis step ratio·step, mean step mean_ratio·step/√F.

    One sweep over the input: the coefficients are refit per block of frames and the decoder's
    reconstruction of the block is compared with it there. Returns the plan and its error.
    """
    f = an.n_frames
    step_c, step_b, step_m = step, step * ratio, step * mean_ratio / np.sqrt(f)
    if an.affine is not None:
        sl, st = step * AFFINE_ALPHA / an.radius, step * AFFINE_ALPHA
        lin = an.affine[:, :, :3] - np.eye(3)
        qa = np.concatenate(
            [np.rint(lin.reshape(f, 9) / sl), np.rint(an.affine[:, :, 3] / st)], 1
        ).astype(np.int64)
        a_hat = _payloads.dequantise_affine(qa, {"lin": sl, "trans": st})[:, :3]
        inv = np.linalg.inv(a_hat[:, :, :3])
    else:
        qa, a_hat, inv, sl, st = None, None, None, 0.0, 0.0
    q_mean = np.rint(an.mean / step_m).astype(np.int64)
    m_hat = q_mean * step_m
    q_bases, e_sigma, solvers = [], [], []
    for s, vt in an.svd:
        qb, e = _quantise_bases(s, vt, step, step_b, an.levels)
        b_hat = qb * (2.0 ** (-e / _payloads.E_SCALE))[:, None]
        # Least squares against the dequantised bases (closed loop): c = yc (G⁺ B̂)ᵀ with the
        # pseudo-inverse of the k×k normal matrix G, because coarse rows can be linearly dependent
        # (G⁺ by lstsq on k right-hand sides: on V of them it cost 10 % of the encode).
        pinv = np.linalg.lstsq(b_hat @ b_hat.T, np.eye(len(qb)), rcond=None)[0]
        solvers.append((pinv @ b_hat).T)
        q_bases.append(qb)
        e_sigma.append(e)
    steps = {"mean": step_m, "bases": [1.0] * 3, "coeffs": [step_c] * 3, "lin": sl, "trans": st}
    q_coeffs = tuple(np.empty((f, len(qb)), np.int64) for qb in q_bases)
    model = _payloads.dequantise(q_mean, q_bases, e_sigma, [c[:0] for c in q_coeffs], qa, steps)
    sse, max_sq = 0.0, 0.0
    for first, block in an.blocks():
        rows = slice(first, first + len(block))
        for i, solver in enumerate(solvers):
            yc = _axis_plane(
                block, None if a_hat is None else a_hat[rows], None if inv is None else inv[rows], i
            )
            yc -= m_hat[:, i]
            q_coeffs[i][rows] = np.rint(yc @ solver / step_c)
        d = reconstruct_block(model, [q[rows] for q in q_coeffs], steps, rows)
        d -= block
        sse += float(np.vdot(d, d))
        max_sq = max(max_sq, float(np.einsum("fvi,fvi->fv", d, d).max()))
    return Plan(steps, q_mean, tuple(q_bases), tuple(e_sigma), q_coeffs, qa), Error(sse, max_sq)


def _quantise_bases(s, vt, step, step_b, levels):
    """Codes int64 [k, V] and exponents int64 [k] of the σ-scaled basis rows at step step_b."""
    k = int(np.sum(s >= 1e-3 * step))
    # In place: at fine steps k is the full rank, and each k × V temporary is large.
    scaled = s[:k, None] * vt[:k]
    scaled /= step_b
    # Rows whose values all round to 0 stay 0 in the prediction loop too (every prediction is
    # then 0): drop them first, since the loop's cost grows with the rows.
    rows = np.flatnonzero(np.any(np.abs(scaled) > 0.5, axis=1))
    scaled, sk = scaled[rows], s[rows]
    if levels is not None:
        scaled = _deadzone_levels(scaled, levels, RESIDUAL_DEADZONE)
    else:
        np.rint(scaled, out=scaled)
    live = np.any(scaled != 0, axis=1)
    qb, sk = scaled[live].astype(np.int64), sk[live]  # all-zero rows cost bytes and add nothing
    e = np.rint(_payloads.E_SCALE * np.log2(np.maximum(sk, step_b) / step_b)).astype(np.int64)
    return qb, e


def _deadzone_levels(t, levels, theta):
    """Integer codes for the real rows t [k, V]: in the decoder's level order, each vertex is its
    prediction (the rounded mean of its parents' codes) plus the residual rounded with a dead zone θ."""
    q = np.zeros(t.shape[::-1])
    tt = t.T
    b = levels.bounds
    seeds = levels.order[: b[1]]
    q[seeds] = np.rint(tt[seeds])
    for ell, (m, n) in enumerate(zip(levels.parents, levels.counts), start=1):
        rows = levels.order[b[ell] : b[ell + 1]]
        pred = (2 * (m @ q) + n[:, None]) // (2 * n[:, None])
        d = tt[rows] - pred
        q[rows] = pred + np.copysign(np.maximum(np.floor(np.abs(d) + (0.5 - theta)), 0.0), d)
    return q.T


def reconstruct(plan: Plan) -> np.ndarray:
    """Frames float64 [F, V, 3] exactly as the decoder computes them (spec/apca.md §5.1)."""
    model = _payloads.dequantise(
        plan.q_mean,
        plan.q_bases,
        plan.e_sigma,
        [c[:0] for c in plan.q_coeffs],
        plan.q_affine,
        plan.steps,
    )
    f = len(plan.q_coeffs[0])
    y = np.empty((f, len(plan.q_mean), 3))
    for s in range(0, f, _BLOCK):
        rows = slice(s, s + _BLOCK)
        y[rows] = reconstruct_block(model, [q[rows] for q in plan.q_coeffs], plan.steps, rows)
    return y


def reconstruct_block(model, q_coeffs, steps, rows: slice) -> np.ndarray:
    """The decoder's frames `rows` [b, V, 3] from `model` = _payloads.dequantise(...) without coefficients
    and the block's coefficient codes (per axis int64 [b, k])."""
    mean, bases, _, affine = model
    y = np.empty((len(q_coeffs[0]), len(mean), 3))
    for a in range(3):
        y[:, :, a] = (q_coeffs[a] * float(steps["coeffs"][a])) @ bases[a] + mean[:, a]
    if affine is not None:
        y = np.matmul(y, affine[rows, :3, :3].transpose(0, 2, 1)) + affine[rows, None, :3, 3]
    return y


def _entropy(block: np.ndarray) -> float:
    b = np.asarray(block).ravel()
    if not b.size:
        return 24.0
    _, counts = np.unique(b, return_counts=True)
    return 24.0 - float(counts @ np.log2(counts / b.size))


def predictor_weights(plan: Plan, levels: _prediction.Levels | None) -> tuple[int, tuple]:
    """Extrapolation weights in quarters with the fewest estimated bits: one for the mean, one
    per basis row (per axis an int64 [k] array); all 0 without mesh levels."""
    if levels is None:
        return 0, tuple(np.zeros(len(qb), np.int64) for qb in plan.q_bases)
    wm = min(
        range(5),
        key=lambda w: sum(_entropy(b) for b in _payloads.mean_blocks(plan.q_mean, levels, w)),
    )
    rows = []
    for qb in plan.q_bases:
        bits = np.array(
            [
                [_entropy(r) for r in _prediction.spatial_residual(qb.T, levels, w).T]
                for w in range(5)
            ]
        ).reshape(5, len(qb))
        rows.append(np.argmin(bits, axis=0).astype(np.int64))
    return wm, tuple(rows)


def rate_bits(plan: Plan, levels: _prediction.Levels | None) -> float:
    """Empirical zeroth-order entropy of the predicted blocks (weights 2/4) plus ~3 header bytes
    per block; the ANS stage codes within a few percent of it (the exact size comes from `pack`)."""
    blocks = _payloads.mean_blocks(plan.q_mean, levels, 2)
    for qb, e, qc in zip(plan.q_bases, plan.e_sigma, plan.q_coeffs):
        blocks += [
            e,
            *_payloads.basis_residuals(qb, plan.q_mean, levels, np.full(len(qb), 2)),
        ] + list(_prediction.delta_residual(qc).T)
    if plan.q_affine is not None:
        d = _prediction.delta_residual(plan.q_affine)
        blocks += [plan.q_affine[0], d[1:, :9], d[1:, 9:]]
    return sum(_entropy(b) for b in blocks)


def pack(plan: Plan, levels: _prediction.Levels | None) -> tuple[dict[str, bytes], int, int]:
    """The chunk payloads, the mean's predictor weight (HEAD.predict_w) and the entropy codec:
    with mesh levels, codec 3 or 2, whichever is smaller (codec 3's contexts lose on a few
    small or noisy clips, by header bytes)."""
    wm, rows = predictor_weights(plan, levels)
    best = None
    for entropy in CODECS if levels is not None else (2,):
        streams = _payloads.pack_streams(
            plan.q_mean,
            plan.q_bases,
            plan.e_sigma,
            plan.q_coeffs,
            plan.q_affine,
            levels,
            wm,
            rows,
            entropy=entropy,
        )
        if best is None or sum(map(len, streams.values())) < sum(map(len, best[0].values())):
            best = (streams, wm, entropy)
    return best


def search(
    an: Analysis, quality: Callable[[Analysis, Error], float], *, ratios=(1.0,), iters: int = 12
) -> tuple[Plan, float] | None:
    """The plan of fewest estimated bits whose `quality(an, error) ≤ 1` (a normalised error).

    For each basis/coefficient step ratio, a secant search in log–log space finds the largest
    coefficient step that meets the target (error ∝ step near the optimum); returns the best
    plan and its estimated bits.
    """
    f, v = an.n_frames, an.n_vertices
    best = None
    for ratio in ratios:
        step = an.denom / np.sqrt(3.0 * f * v) * 1e-2
        passing, lo, hi = None, 0.0, np.inf  # largest passing and smallest failing steps
        for _ in range(iters):
            plan, err = quantise(an, step=step, ratio=ratio)
            q = quality(an, err)
            if q <= 1.0:
                lo = max(lo, step)
                if passing is None or step > passing[0]:
                    passing = (step, plan)
                if q >= 0.97:
                    break
            else:
                hi = min(hi, step)
            del plan  # O(F·k + k·V): not alive beside the next candidate's
            # Secant in log–log space (error ∝ step), kept inside the bracket: rounding makes
            # the error jumpy on small meshes.
            step *= float(np.clip(0.985 / max(q, 1e-12), 1 / 16, 16))
            if lo > 0 and np.isfinite(hi) and not lo < step < hi:
                step = float(np.sqrt(lo * hi))
        if passing is None:
            continue
        bits = rate_bits(passing[1], an.levels)
        if best is None or bits < best[1]:
            best = (passing[1], bits)
    return best


def kg_quality(target: float) -> Callable[[Analysis, Error], float]:
    """KG (percent, DESIGN.md) over `target`."""
    return lambda an, err: 100.0 * np.sqrt(err.sse) / (an.denom * target)


def max_error_quality(bound: float) -> Callable[[Analysis, Error], float]:
    """Largest vertex error over `bound` times the bounding-box diagonal."""
    return lambda an, err: float(np.sqrt(err.max_sq)) / (bound * an.diag)


def encode_rd(
    analyse: Callable[[str | None, int | None], Analysis | None],
    n_frames: int,
    *,
    kg: float | None,
    bpvf: float | None,
    max_error: float | None,
    affine: bool,
    assemble,
) -> bytes:
    """The smallest file meeting one target: KG ≤ kg (%), max vertex error ≤ max_error (fraction of
    the bounding-box diagonal), or size ≤ bpvf (then the least KG). Affine on/off is decided by
    the same comparison. `analyse(track, rank)` gives the analysis of the input under a track
    (None where the track is unstable) with at least `rank` singular triplets per axis (None: its
    default); a search whose plan uses every triplet of a truncated analysis is redone with twice
    the rank, and so is one that found no plan. `assemble(plan, streams, weights, levels, params, entropy)` frames the file."""
    quality = (
        max_error_quality(max_error)
        if max_error is not None
        else kg_quality(kg if kg is not None else DEFAULT_KG)
    )
    best = None  # (cost, plan, levels, params): only what the file needs, to bound memory
    for track in ("similarity", None) if affine and n_frames > 1 else (None,):
        an = analyse(track, None)
        while an is not None:
            budget = bpvf * an.n_frames * an.n_vertices / 8.0 if bpvf is not None else None
            found = _fit_budget(an, budget, assemble) if budget is not None else search(an, quality)
            if not (any(an.truncated) and (found is None or _rank_binds(an, found[0]))):
                break
            an = analyse(track, 2 * max(len(s) for s, _ in an.svd))
        if an is None:
            continue  # a flat or collapsing shape has no stable inverse affine
        if found is not None and (best is None or found[1] < best[0]):
            best = (found[1], found[0], an.levels, _params(an))
        del an, found
    if best is None:
        raise ValueError("no quantisation meets the target; loosen kg, max_error or bpvf")
    _, plan, levels, params = best
    streams, weight, entropy = pack(plan, levels)
    return assemble(plan, streams, weight, levels, params, entropy)


def _rank_binds(an: Analysis, plan: Plan) -> bool:
    """Whether the plan keeps every row of an axis whose SVD was truncated: more rows might
    have paid off."""
    return any(t and len(qb) >= len(s) for t, qb, (s, _) in zip(an.truncated, plan.q_bases, an.svd))


def _params(an: Analysis) -> dict:
    return {"affine": an.track or "none"}


def _fit_budget(an: Analysis, budget: float, assemble) -> tuple[Plan, float] | None:
    """(plan, squared error) with the least error whose whole file fits `budget` bytes.

    Bisection on log step with the estimated rate, then exact sizes: the step grows by 2 %
    until the assembled file fits."""

    def size(plan):
        streams, w, entropy = pack(plan, an.levels)
        return len(assemble(plan, streams, w, an.levels, _params(an), entropy)), sum(
            map(len, streams.values())
        )

    lo, hi = np.log(an.denom * 1e-9 + 1e-30), np.log(an.denom + 1e-30)
    plan, _ = quantise(an, step=float(np.exp(hi)), ratio=1.0)
    total, streams = size(plan)
    overhead = total - streams  # HEAD, table, FACES, META
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        plan, _ = quantise(an, step=float(np.exp(mid)), ratio=1.0)
        if rate_bits(plan, an.levels) / 8.0 <= budget - overhead:
            hi = mid
        else:
            lo = mid
    step, fit = float(np.exp(hi)), None
    for _ in range(30):
        plan, err = quantise(an, step=step, ratio=1.0)
        n = size(plan)[0]
        if n <= budget:
            fit = (plan, err.sse)
            if n >= 0.99 * budget:
                break
            step /= 1.01
        else:
            if fit is not None:
                break
            step *= float(np.clip(n / budget, 1.01, 2.0))
    return fit
