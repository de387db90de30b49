"""The rate–distortion search: the plan of fewest bytes that meets a quality or size target.

With the SVD Y_a − M_a = U Σ Vᵀ of the analysis (`_analysis`), both factors are quantised
σ-scaled (spec/apca.md §5.1):
- bases: codes rint(σ_i V_i / Δ_b), dequantised with the row step 2^(−e_i/8),
  e_i = rint(8 log2(σ_i/Δ_b)), so a row holds σ_i/Δ_b levels; rows that quantise to all zeros
  are dropped, so k follows from the step (k = 0 is allowed); with faces, the codes are chosen
  in the decoder's prediction loop (each row with the extrapolation weight the coder will likely
  pick, `_loop_weights`) with a dead zone on the residual (what is entropy-coded),
  then again by rate–distortion (RDOQ, `_rdoq_rows`): each residual takes the nearer of the two
  integers nearest it in (error)² + λ·(bits under codec 3's context of that residual); before
  that, each row is refitted towards cheaper mesh-prediction residuals (`_basis_refit`, REFIT);
  rows of σ < PRUNE_DEFAULT · Δ · √((V + F)/12) are left out (`Analysis.prune`);
- coefficients: refit by least squares to the dequantised bases (closed loop), one step Δ_c;
- mean shape: step Δ_c/√F, because its error is paid in every frame;
- track: L_t − I and u_t with steps α·Δ_c/r and α·Δ_c (r the reference's RMS radius).
These settings won the ablations of benchmarks/rd_ablation.py (benchmarks/results/rd_notes.txt).
The search finds the largest Δ_c that meets the target (to within CLOSE): the rate is the
empirical entropy of the predicted integers, the distortion the exact error of the decoder's
reconstruction, computed block by block in one sweep over the input per candidate step; the
chosen plan is then coded for real (`_payloads`), with the smaller of entropy codecs 2 and 3.

based on: Lee, Kao, Tseng, Jong & Lin, "3D Animation Compression Using Affine Transformation
Matrix and Principal Component Analysis", IEICE Trans. Inf. & Syst. E90-D(7), 2007.
"""

from __future__ import annotations

import dataclasses
import weakref
from collections.abc import Callable

import numpy as np

from ._analysis import BLOCK, Analysis, Error, axis_plane, kg_quality, max_error_quality
from ._container import PREDICT_INDEX, PREDICT_MESH, Envelope, file_bytes
from ._errors import ApcaError
from ._payloads import basis_residuals, mean_blocks, pack_streams
from ._prediction import Levels, delta_residual, spatial_residuals
from ._quantisation import E_SCALE, dequantise_affine, dequantise_model
from ._skin_codec import CodedSkin, skin_apply

Note = Callable[[str], None]  # hears a one-line status of each candidate step

AFFINE_ALPHA = 0.02
RESIDUAL_DEADZONE = 0.1  # of a step, on the mesh-predicted basis residuals
# RDOQ's λ in (code steps)² per bit: the high-rate slope of a uniform quantiser is Δ²·ln 2/6
# ≈ 0.12 Δ² per bit; 0.1 and 0.15 tied on the shared clips, 0.2 lost on horse-gallop
# (benchmarks/results/rdoq.txt). 0 turns RDOQ off (the dead zone alone, as before 1.5).
RDOQ_LAMBDA = 0.1
LOOP_WEIGHTS = True
# The rate-aware refit of the basis rows before quantisation (`_basis_refit.refit_rows`): its
# strength c in code steps² per unit of the log-rate penalty; 0 turns it off (as before).
# The loop keeps the weights of the rows before the refit (choosing them again on the refitted
# rows changed no byte on the shared clips and took 10 % of the encode).
REFIT = 0.15
DEFAULT_KG = 0.5  # target KG error (percent) when no target is given
# Row floors (`Analysis.prune`): every search leaves out rows of σ < PRUNE_DEFAULT·Δ·√((V+F)/12);
# the chosen track is searched again at PRUNE and the smaller coding kept (1 won on
# chickenCrossing, pdance and horse-gallop, 2 on pcow: benchmarks/results/rdoq.txt).
PRUNE_DEFAULT = 1.0
PRUNE = 2.0
# A passing step ends the search when its error is ≥ CLOSE of the target, or ≥ 97 % of it from
# the CLOSE_AFTER-th step on, the second of a warm-started search (the error jumps with the
# rounding: 99.5 % can take all 12 steps).
CLOSE = 0.985
CLOSE_AFTER = 3
AIM = 0.992  # the secant's aim, in the middle of [CLOSE, 1]
CODECS = (2, 3)  # entropy codecs tried with mesh levels (the conformance vectors pin one)


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """Integers and steps of one encode (what the file stores)."""

    steps: dict
    q_mean: np.ndarray  # int64 [V, 3]
    q_bases: tuple  # per axis int64 [k, V]
    e_sigma: tuple  # per axis int64 [k]
    q_coeffs: tuple  # per axis int64 [F, k]
    q_affine: np.ndarray | None  # int64 [F, 12]


def quantise_plan(
    an: Analysis, *, step: float, ratio: float = 1.0, mean_ratio: float = 1.0
) -> tuple[Plan, Error]:
    """Quantise at coefficient step `step`, basis step ratio·step, mean step mean_ratio·step/√F.

    One sweep over the input: the coefficients are refit per block of frames and the decoder's
    reconstruction of the block is compared with it there. Returns the plan and its error.
    """
    f = an.n_frames
    step_c, step_b, step_m = step, step * ratio, step * mean_ratio / np.sqrt(f)
    if an.skin is not None and an.skin.coded.parents is not None:
        # 1.5 hierarchy files write each HEAD float in its shortest exact form: float32 steps.
        step_c, step_m = float(np.float32(step_c)), float(np.float32(step_m))
    if an.affine is not None:
        sl, st = step * AFFINE_ALPHA / an.radius, step * AFFINE_ALPHA
        lin = an.affine[:, :, :3] - np.eye(3)
        qa = np.concatenate(
            [np.rint(lin.reshape(f, 9) / sl), np.rint(an.affine[:, :, 3] / st)], 1
        ).astype(np.int64)
        a_hat = dequantise_affine(qa, {"lin": sl, "trans": st})[:, :3]
        inv = np.linalg.inv(a_hat[:, :, :3])
    else:
        qa, a_hat, inv, sl, st = None, None, None, 0.0, 0.0
    q_mean = np.rint(an.mean / step_m).astype(np.int64)
    m_hat = q_mean * step_m
    q_bases, e_sigma, solvers = [], [], []
    # A row of singular value σ removes σ² of truncation error at the price of about
    # (V + F)·Δ²/12 of quantisation error (its V basis and F coefficient codes) and their bytes:
    # with `an.prune` > 0 (PRUNE_DEFAULT, PRUNE), rows below prune · Δ · √((V + F)/12) are left out.
    floor = an.prune * step * np.sqrt((an.n_vertices + f) / 12.0)
    for s, vt in an.svd:
        live = s >= floor
        qb, e = _quantise_bases(s[live], vt[live], step, step_b, an.levels)
        b_hat = qb * (2.0 ** (-e / E_SCALE))[:, None]
        # Least squares against the dequantised bases (closed loop): c = yc (G⁺ B̂)ᵀ with the
        # pseudo-inverse of the k×k normal matrix G, because coarse rows can be linearly dependent
        # (G⁺ by lstsq on k right-hand sides: on V of them it cost 10 % of the encode).
        pinv = np.linalg.lstsq(b_hat @ b_hat.T, np.eye(len(qb)), rcond=None)[0]
        solvers.append((pinv @ b_hat).T)
        q_bases.append(qb)
        e_sigma.append(e)
    steps = {"mean": step_m, "bases": [1.0] * 3, "coeffs": [step_c] * 3, "lin": sl, "trans": st}
    q_coeffs = tuple(np.empty((f, len(qb)), np.int64) for qb in q_bases)
    model = dequantise_model(q_mean, q_bases, e_sigma, [c[:0] for c in q_coeffs], qa, steps)
    sse, max_sq = 0.0, 0.0
    for first, block in an.blocks():
        rows = slice(first, first + len(block))
        # Skinned (format 1.4): the PCA fits the rest-space residual, the error is the skinned
        # frames' (the blend of rotations shrinks or grows the residual's error per vertex).
        source = block if an.skin is None else an.skin.residual[rows]
        for i, solver in enumerate(solvers):
            yc = axis_plane(
                source,
                None if a_hat is None else a_hat[rows],
                None if inv is None else inv[rows],
                i,
            )
            yc -= m_hat[:, i]
            q_coeffs[i][rows] = np.rint(yc @ solver / step_c)
        d = block_frames(model, [q[rows] for q in q_coeffs], steps, rows)
        if an.skin is not None:
            d = skin_apply(an.skin.skin, rows, d)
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
        w = _loop_weights(scaled, levels) if LOOP_WEIGHTS else None
        if REFIT > 0 and len(scaled):
            from ._basis_refit import refit_rows

            scaled = refit_rows(
                scaled, levels, np.zeros(len(scaled)) if w is None else w, strength=REFIT
            )
        if RDOQ_LAMBDA > 0:
            _, mag = _deadzone_levels(scaled, levels, RESIDUAL_DEADZONE, magnitudes=True, w=w)
            scaled = _rdoq_rows(scaled, mag, levels, lam=RDOQ_LAMBDA, w=w)
        else:
            scaled = _deadzone_levels(scaled, levels, RESIDUAL_DEADZONE, w=w)
    else:
        np.rint(scaled, out=scaled)
    live = np.any(scaled != 0, axis=1)
    qb, sk = scaled[live].astype(np.int64), sk[live]  # all-zero rows cost bytes and add nothing
    e = np.rint(E_SCALE * np.log2(np.maximum(sk, step_b) / step_b)).astype(np.int64)
    return qb, e


def _loop_weights(t, levels) -> np.ndarray:
    """Per row of t [k, V] the extrapolation weight (0..4 quarters) of least Σ |residual| of its
    rounded values: the weight the coder will likely choose (`predictor_weights`)."""
    from ._prediction_kernel import residual_sums

    q = np.rint(t).astype(np.int64)
    sums = residual_sums(q, levels.order, levels.bounds, levels.ptr, levels.index, 5)
    return np.argmin(sums, axis=0)


def _deadzone_levels(t, levels, theta, *, magnitudes: bool = False, w=None):
    """Integer codes for the real rows t [k, V]: in the decoder's level order, each vertex is its
    prediction (the rounded mean of its parents' codes) plus the residual rounded with a dead
    zone θ (compiled: `_prediction_kernel.deadzone_rows`). With `magnitudes`, also the
    |residuals| [V, k] by vertex (the seeds' |codes|)."""
    from ._prediction_kernel import deadzone_rows

    weights = np.zeros(len(t), np.int64) if w is None else np.asarray(w, np.int64)
    q, mag = deadzone_rows(
        np.ascontiguousarray(t, dtype=np.float64),
        levels.order,
        levels.bounds,
        levels.ptr,
        levels.index,
        weights,
        float(theta),
    )
    return (q.T, mag) if magnitudes else q.T


def _rdoq_rows(t, mag, levels: Levels, *, lam: float, w=None) -> np.ndarray:
    """Integer codes [k, V] for the real rows t [k, V] by rate–distortion optimised quantisation,
    in the decoder's level order (closed loop, as `_deadzone_levels`): each mesh-predicted
    residual d becomes the magnitude m ∈ {⌊|d| + ½⌋, ⌊|d| + ½⌋ − 1} (sign of d) of the least
    (|d| − m)² + lam · bits(m). bits(m) is a zero-inflated geometric model per row and codec-3
    context class (`_contexts`: activity of the earlier rows + 2 · max |parent residual|), fitted
    to the |residuals| mag [V, k] (by vertex) of the dead-zone pass; the class of each residual
    is taken from its parents as this pass codes them, the activity from the dead-zone pass.

    based on: Karczewicz, Ye & Chong, "Rate distortion optimized quantization", ITU-T VCEG-AH21,
    2008 (the two-candidate decision, here with a static rate estimate)."""
    from ._contexts import EDGES

    start, index = _parent_table(levels)
    act = _activity(mag)
    padded = np.vstack([mag, np.zeros((1, mag.shape[1]))])
    top = np.maximum.reduceat(padded[index], start[:-1], axis=0)
    down1, down = _context_bits(mag, np.searchsorted(EDGES, act + 2 * top, side="right"))
    down1 *= lam
    down *= lam
    from ._prediction_kernel import rdoq_rows

    # The closed loop, compiled: (a − m + 1)² − (a − m)² = 2(a − m) + 1 is the error that m − 1
    # adds, against the bits it saves.
    out = rdoq_rows(
        np.ascontiguousarray(t, dtype=np.float64),
        np.ascontiguousarray(mag, dtype=np.float64),
        act,
        down1,
        down,
        EDGES.astype(np.float64),
        levels.order,
        levels.bounds,
        levels.ptr,
        levels.index,
        np.zeros(len(t), np.int64) if w is None else np.asarray(w, np.int64),
    )
    return out.T


def _activity(mag: np.ndarray) -> np.ndarray:
    """Codec 3's activity before each row [V, k] from |residuals| mag [V, k]: a ← ⌊a/2⌋ + |r|."""
    a = np.zeros(mag.shape, np.int64)
    m = mag.astype(np.int64)
    for i in range(1, mag.shape[1]):
        a[:, i] = (a[:, i - 1] >> 1) + m[:, i - 1]
    return a


def _context_bits(mag: np.ndarray, cls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bits saved per class and row [N_CLASSES, k] by |r| 1 → 0 and by each step m → m − 1 ≥ 1,
    under a zero-inflated geometric fit to the |residuals| mag [V, k] of each (class, row),
    shrunk towards the row's own fit by 2 pseudo-samples (sparse classes)."""
    from ._contexts import N_CLASSES

    k = mag.shape[1]
    at = (cls * k + np.arange(k)).ravel()
    size = N_CLASSES * k

    def counts(weights=None):
        return np.bincount(at, weights, minlength=size).reshape(N_CLASSES, k)

    nz = (mag > 0).ravel().astype(np.float64)
    n, z, total = counts(), counts(nz), counts(mag.ravel())
    rn, rz, rt = n.sum(0), z.sum(0), total.sum(0)
    p0_row = (rn - rz + 0.5) / (rn + 1.0)
    ex_row = (rt - rz + 0.5) / (rz + 1.0)
    p0 = (n - z + 2.0 * p0_row + 0.5) / (n + 3.0)
    ex = (total - z + 2.0 * ex_row + 0.5) / (z + 3.0)
    rho = np.clip(ex / (1.0 + ex), 1e-3, 0.999)
    # bits(0) = −log2 p0; bits(m ≥ 1) = −log2(1 − p0) + 1 (sign) − log2((1 − ρ) ρ^(m−1))
    return np.log2(p0 / (1.0 - p0)) + 1.0 - np.log2(1.0 - rho), -np.log2(rho)


_PARENT_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _parent_table(levels: Levels) -> tuple:
    """`_contexts.parent_table` of these levels, once per Levels."""
    if levels not in _PARENT_TABLES:
        from ._contexts import parent_table

        _PARENT_TABLES[levels] = parent_table(levels)
    return _PARENT_TABLES[levels]


def plan_frames(plan: Plan) -> np.ndarray:
    """Frames float64 [F, V, 3] exactly as the decoder computes them (spec/apca.md §5.1)."""
    model = dequantise_model(
        plan.q_mean,
        plan.q_bases,
        plan.e_sigma,
        [c[:0] for c in plan.q_coeffs],
        plan.q_affine,
        plan.steps,
    )
    f = len(plan.q_coeffs[0])
    y = np.empty((f, len(plan.q_mean), 3))
    for s in range(0, f, BLOCK):
        rows = slice(s, s + BLOCK)
        y[rows] = block_frames(model, [q[rows] for q in plan.q_coeffs], plan.steps, rows)
    return y


def block_frames(model, q_coeffs, steps, rows: slice) -> np.ndarray:
    """The decoder's frames `rows` [b, V, 3] from `model` = `dequantise_model(...)` without
    coefficients
    and the block's coefficient codes (per axis int64 [b, k])."""
    mean, bases, _, affine = model
    y = np.empty((len(q_coeffs[0]), len(mean), 3))
    for a in range(3):
        y[:, :, a] = (q_coeffs[a] * float(steps["coeffs"][a])) @ bases[a] + mean[:, a]
    if affine is not None:
        y = np.matmul(y, affine[rows, :3, :3].transpose(0, 2, 1)) + affine[rows, None, :3, 3]
    return y


def _entropy_bits(block: np.ndarray) -> float:
    b = np.asarray(block).ravel()
    if not b.size:
        return 24.0
    _, counts = np.unique(b, return_counts=True)
    return 24.0 - float(counts @ np.log2(counts / b.size))


def predictor_weights(plan: Plan, levels: Levels | None) -> tuple[int, tuple]:
    """Extrapolation weights in quarters with the fewest estimated bits: one for the mean, one
    per basis row (per axis an int64 [k] array); all 0 without mesh levels."""
    if levels is None:
        return 0, tuple(np.zeros(len(qb), np.int64) for qb in plan.q_bases)
    wm = min(
        range(5),
        key=lambda w: sum(_entropy_bits(b) for b in mean_blocks(plan.q_mean, levels, w)),
    )
    rows = []
    for qb in plan.q_bases:
        residuals = spatial_residuals(qb.T, levels, range(5))
        bits = np.array([[_entropy_bits(r) for r in res.T] for res in residuals]).reshape(
            5, len(qb)
        )
        rows.append(np.argmin(bits, axis=0).astype(np.int64))
    return wm, tuple(rows)


def rate_bits(plan: Plan, levels: Levels | None) -> float:
    """Empirical zeroth-order entropy of the predicted blocks (weights 2/4) plus ~3 header bytes
    per block; the ANS stage codes within a few percent of it (the exact size comes from
    `code_plan`)."""
    blocks = mean_blocks(plan.q_mean, levels, 2)
    for qb, e, qc in zip(plan.q_bases, plan.e_sigma, plan.q_coeffs):
        blocks += [
            e,
            *basis_residuals(qb, plan.q_mean, levels, np.full(len(qb), 2)),
        ] + list(delta_residual(qc).T)
    if plan.q_affine is not None:
        d = delta_residual(plan.q_affine)
        blocks += [plan.q_affine[0], d[1:, :9], d[1:, 9:]]
    return sum(_entropy_bits(b) for b in blocks)


def code_plan(
    plan: Plan, levels: Levels | None, skin: CodedSkin | None = None
) -> tuple[dict[str, bytes], int, int]:
    """The chunk payloads, the mean's predictor weight (HEAD.predict_w) and the entropy codec:
    with mesh levels, codec 3 or 2, whichever is smaller (codec 3's contexts lose on a few
    small or noisy clips, by header bytes); with a skin, SKIN and JOINTS are among them."""
    wm, rows = predictor_weights(plan, levels)
    best = None
    for entropy in CODECS if levels is not None else (2,):
        streams = pack_streams(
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
        if skin is not None:
            streams.update(skin.payloads(entropy))
        if best is None or sum(map(len, streams.values())) < sum(map(len, best[0].values())):
            best = (streams, wm, entropy)
    return best


def search(
    an: Analysis,
    quality: Callable[[Analysis, Error], float],
    *,
    ratios=(1.0,),
    iters: int = 12,
    note: Note | None = None,
    start: float | None = None,
) -> tuple[Plan, float] | None:
    """The plan of fewest estimated bits whose `quality(an, error) ≤ 1` (a normalised error).

    For each basis/coefficient step ratio, a secant search in log–log space finds the largest
    coefficient step that meets the target (error ∝ step near the optimum), from the step
    `start` (None: 1 % of the RMS spread); returns the best plan and its estimated bits.
    `note(text)` hears each candidate step (one sweep each).
    """
    say = note or _silent
    f, v = an.n_frames, an.n_vertices
    best = None
    for ratio in ratios:
        step = start if start is not None else an.denom / np.sqrt(3.0 * f * v) * 1e-2
        passing, lo, hi = None, 0.0, np.inf  # largest passing and smallest failing steps
        for i in range(iters):
            plan, err = quantise_plan(an, step=step, ratio=ratio)
            q = quality(an, err)
            say(f"step {i + 1} (≤ {iters}): error {q:.0%} of the target")
            if q <= 1.0:
                lo = max(lo, step)
                if passing is None or step > passing[0]:
                    passing = (step, plan)
                if q >= CLOSE or (q >= 0.97 and i + 1 >= (CLOSE_AFTER if start is None else 2)):
                    break
            else:
                hi = min(hi, step)
            del plan  # O(F·k + k·V): not alive beside the next candidate's
            # Secant in log–log space (error ∝ step), kept inside the bracket: rounding makes
            # the error jumpy on small meshes.
            step *= float(np.clip(AIM / max(q, 1e-12), 1 / 16, 16))
            if lo > 0 and np.isfinite(hi) and not lo < step < hi:
                step = float(np.sqrt(lo * hi))
        if passing is None:
            continue
        bits = rate_bits(passing[1], an.levels) + (0.0 if an.skin is None else an.skin.bits)
        if best is None or bits < best[1]:
            best = (passing[1], bits)
    return best


@dataclasses.dataclass(frozen=True, eq=False)
class Coded:
    """The search's result: a plan and its chunk payloads, and the HEAD fields they imply."""

    plan: Plan
    streams: dict[str, bytes]  # MEAN, BASES, COEFFS and (with a track) AFFINE payloads
    entropy: int  # HEAD.entropy: codec 2 or 3
    predict_w: int  # HEAD.predict_w: the mean's extrapolation weight in quarters
    mesh: bool  # HEAD.predict 1 (mesh levels) rather than 0 (index order)
    params: dict  # HEAD.encoder entries of the policy (the track)
    skin: CodedSkin | None = None  # HEAD.skin, SKIN and JOINTS (format 1.4); in `streams`

    def file(self, envelope: Envelope) -> bytes:
        """The bytes of a format-1.1 (codec 2, spec/apca.md §6.3) or 1.2 (codec 3, §6.5) file;
        1.3 with FACES codec 2 or 3, 1.4 with a skin (§6.7)."""
        return file_bytes(
            envelope,
            n_frames=int(self.plan.q_coeffs[0].shape[0]),
            n_vertices=int(self.plan.q_mean.shape[0]),
            ks=[len(b) for b in self.plan.q_bases],
            affine=self.plan.q_affine is not None,
            entropy=self.entropy,
            steps=self.plan.steps,
            params=self.params,
            streams=self.streams,
            predict=PREDICT_MESH if self.mesh else PREDICT_INDEX,
            predict_w=int(self.predict_w),
            skin=None if self.skin is None else self.skin.head(),
        )


def search_target(
    analyse: Callable[[str | None, int | None], Analysis | None],
    n_frames: int,
    *,
    kg: float | None,
    bpvf: float | None,
    max_error: float | None,
    affine: bool,
    envelope: Envelope,
    note: Note | None = None,
    refine: Callable[[Analysis, Plan], Analysis | None] | None = None,
    skins: tuple = (),
    forced: bool = False,
) -> Coded:
    """The smallest coding meeting one target: KG ≤ kg (%), max vertex error ≤ max_error (fraction
    of the bounding-box diagonal), or a whole file (with `envelope`) ≤ bpvf (then the least KG).
    Affine on/off is decided by the same comparison. `analyse(track, rank)` gives the analysis of
    the input under a track (None where the track is unstable) with at least `rank` singular
    triplets per axis (None: its default); a search whose plan uses every triplet of a truncated
    analysis is redone with twice the rank, and so is one that found no plan. `note(text)`
    hears a one-line status of every candidate step (each a sweep over the input, some a
    whole file coding), e.g. for a progress display. Every track is searched with its rows of
    σ < PRUNE_DEFAULT · Δ · √((V + F)/12) left out; with a quality target (or `refine`) the
    chosen blend-shape track is searched again at PRUNE, and with `refine(an, plan)` (the refine
    tool: an analysis re-fitted at the plan's basis counts, `_refine`, or None) then on the
    refined analysis at the counts of the cheaper plan; the cheapest plan is kept.
    `skins`: further tracks for `analyse`, skinned ones (format 1.4), compared with the others
    (only those when `forced`); the best skinned and the best blend-shape coding are both coded
    and the smaller file is kept, so allowing a skin never makes a file larger."""
    quality = (
        max_error_quality(max_error)
        if max_error is not None
        else kg_quality(kg if kg is not None else DEFAULT_KG)
    )
    # Per family (blend shapes, skinned): (cost, plan, levels, params, coding or None, skin).
    bests: dict[bool, tuple] = {}
    kept = None  # the best blend-shape track's (analysis, search result, budget)
    tracks = ("similarity", None) if affine and n_frames > 1 else (None,)
    for track in (() if forced else tracks) + tuple(skins):
        an = _pruned(analyse(track, None))
        while an is not None:
            say = _prefixed(note, f"{track or 'no'} track")
            budget = bpvf * an.n_frames * an.n_vertices / 8.0 if bpvf is not None else None
            found = (
                _fit_budget(an, budget, envelope, note=say)
                if budget is not None
                else search(an, quality, note=say)
            )
            if not (any(an.truncated) and (found is None or _rank_binds(an, found[0]))):
                break
            an = _pruned(analyse(track, 2 * max(len(s) for s, _ in an.svd)))
        if an is None:
            continue  # a flat or collapsing shape has no stable inverse affine
        family, best = an.skin is not None, bests.get(an.skin is not None)
        if found is not None and (best is None or found[1] < best[0]):
            coded = found[2] if len(found) > 2 else None  # the budget search coded its plan
            bests[family] = (found[1], found[0], an.levels, _params(an), coded, _skin_of(an))
            if not family and (refine is not None or (budget is None and PRUNE > PRUNE_DEFAULT)):
                kept = (an, found, budget)
        del an, found
    if kept is not None:
        an, found = _refine_track(*kept, refine, quality, envelope, note)
        if found is not kept[1]:
            coded = found[2] if len(found) > 2 else None
            bests[False] = (found[1], found[0], an.levels, _params(an), coded, None)
        del an, found, kept
    codings = [
        coded if coded is not None else _coded(plan, levels, params, skin)
        for _, plan, levels, params, coded, skin in bests.values()
    ]
    if not codings:  # data-dependent (e.g. a budget below the fixed size of the file)
        target = (
            f"bpvf {bpvf:g}"
            if bpvf is not None
            else f"max_error {max_error:g}"
            if max_error is not None
            else f"kg {kg if kg is not None else DEFAULT_KG:g}"
        )
        raise ApcaError(f"no quantisation meets the target {target}; loosen it")
    if bpvf is not None:  # each fits the budget: the least error wins
        return min(zip(bests.values(), codings), key=lambda bc: bc[0][0])[1]
    return min(codings, key=lambda c: len(c.file(envelope)))


def _pruned(an: Analysis | None) -> Analysis | None:
    return None if an is None else dataclasses.replace(an, prune=PRUNE_DEFAULT)


def _floor_binds(an: Analysis, plan: Plan, prune: float) -> bool:
    """Whether the floor `prune` would leave out a row that `plan` keeps (at its own step)."""
    if prune <= an.prune:
        return False
    floor = prune * float(plan.steps["coeffs"][0]) * np.sqrt((an.n_vertices + an.n_frames) / 12.0)
    return any(int(np.sum(s >= floor)) < len(qb) for (s, _), qb in zip(an.svd, plan.q_bases))


def _refine_track(an, found, budget, refine, quality, envelope, note):
    """The chosen track searched again with more of its low rows pruned (`Analysis.prune` =
    PRUNE: at the same step they may cost more error than the bytes they save), then with the
    refine tool (`refine` not None) on `refine(an, plan)` at the counts of the cheaper plan;
    each kept where cheaper. Plans within 1 % of each other by the rate estimate are compared by
    their coded whole files (the estimate can rank them the wrong way round). Returns
    (analysis, result)."""
    exact = budget is not None  # the budget search compares coded files already

    def coded(a, f):
        if len(f) > 2:
            return f
        c = _coded(f[0], a.levels, _params(a), None)
        return f[0], 8.0 * len(c.file(envelope)), c

    pruned = dataclasses.replace(an, prune=PRUNE)
    steps = (
        ("pruned", lambda a, p: pruned if _floor_binds(a, p, PRUNE) else None),
        ("refined", refine),
    )
    for what, make in steps if refine is not None else steps[:1]:
        better = make(an, found[0])
        if better is None:
            continue
        say = _prefixed(note, f"{what} {an.track or 'no'} track")
        again = (
            _fit_budget(better, budget, envelope, note=say)
            if budget is not None
            else search(better, quality, note=say, start=float(found[0].steps["coeffs"][0]))
        )
        if again is None:
            continue
        if not exact and abs(again[1] - found[1]) < 0.01 * found[1]:
            exact = True
        if exact and budget is None:
            found, again = coded(an, found), coded(better, again)
        if again[1] < found[1]:
            an, found = better, again
    return an, found


def _coded(plan: Plan, levels: Levels | None, params: dict, skin: CodedSkin | None) -> Coded:
    streams, weight, entropy = code_plan(plan, levels, skin)
    return Coded(plan, streams, entropy, weight, levels is not None, params, skin)


def _rank_binds(an: Analysis, plan: Plan) -> bool:
    """Whether the plan keeps every row of an axis whose SVD was truncated: more rows might
    have paid off."""
    return any(t and len(qb) >= len(s) for t, qb, (s, _) in zip(an.truncated, plan.q_bases, an.svd))


def _silent(text: str) -> None:
    pass


def _prefixed(note: Note | None, prefix: str) -> Note:
    return _silent if note is None else lambda text: note(f"{prefix}: {text}")


def _params(an: Analysis) -> dict:
    if an.skin is not None:
        return {"affine": "none", "skin": an.skin.coded.n_bones}
    return {"affine": an.track or "none"}


def _skin_of(an: Analysis) -> CodedSkin | None:
    return None if an.skin is None else an.skin.coded


def _fit_budget(
    an: Analysis, budget: float, envelope: Envelope, *, note: Note | None = None
) -> tuple[Plan, float, Coded] | None:
    """(plan, squared error, its coding) with the least error whose whole file fits `budget`
    bytes.

    Bisection on log step with the estimated rate, then exact sizes of the framed file: the step
    shrinks by 1 % while the file fits below 99 % of the budget (grows while it does not fit).
    `note(text)` hears each candidate step."""
    say = note or _silent

    def size(plan):
        coded = _coded(plan, an.levels, _params(an), _skin_of(an))
        return len(coded.file(envelope)), sum(map(len, coded.streams.values())), coded

    lo, hi = np.log(an.denom * 1e-9 + 1e-30), np.log(an.denom + 1e-30)
    plan, _ = quantise_plan(an, step=float(np.exp(hi)), ratio=1.0)
    total, streams, _ = size(plan)
    overhead = total - streams  # HEAD, table, FACES, META
    for i in range(_BISECTIONS):
        mid = 0.5 * (lo + hi)
        plan, _ = quantise_plan(an, step=float(np.exp(mid)), ratio=1.0)
        estimate = rate_bits(plan, an.levels) / 8.0
        say(f"step {i + 1} (of {_BISECTIONS}): about {estimate + overhead:.0f} of {budget:.0f} B")
        if estimate <= budget - overhead:
            hi = mid
        else:
            lo = mid
    step, fit = float(np.exp(hi)), None
    for i in range(_SIZINGS):
        plan, err = quantise_plan(an, step=step, ratio=1.0)
        n, _, coded = size(plan)
        say(f"coded step {i + 1} (≤ {_SIZINGS}): {n} of {budget:.0f} B")
        if n <= budget:
            fit = (plan, err.sse, coded)  # coded once: the file needs no second coding
            if n >= 0.99 * budget:
                break
            step /= 1.01
        else:
            if fit is not None:
                break
            step *= float(np.clip(n / budget, 1.01, 2.0))
    return fit


_BISECTIONS = 14  # on the estimated rate
_SIZINGS = 30  # whole-file codings at most
