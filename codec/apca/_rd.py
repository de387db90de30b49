"""Rate–distortion encoder policy of format 1.1: σ-scaled two-step quantisation of both PCA
factors, a Lagrangian search over (k, steps), closed-loop integer prediction.

Model per axis a (thesis ch. 5, Lee et al. 2007): Y_a = m_a + Σ_i c_{a,i} b_{a,i} in the frames
normalised by a per-frame affine A_t (optional). With the SVD Y_a − m̂_a = U Σ Vᵀ:
- bases are quantised σ-scaled, B_{a,i,v} = round(σ_i V_{v,i} / Δ_b), and dequantised as
  b_{a,i} = Δ_b B_{a,i} / s_{a,i} with s_{a,i} = 2^(e_{a,i}/8) Δ_b (e an integer ≈ 8 log2(σ_i/Δ_b));
- coefficients are refit to the dequantised bases by least squares, then quantised with one
  step Δ_c: C_{a,t,i} = round(c*_{a,t,i} / Δ_c). A component whose σ_i is below the step codes
  to (nearly) all zeros at no cost, so k follows from the steps; k is still searched.
- mean shape: M = round(m / Δ_m) with Δ_m = Δ_c / √F (it is paid in every frame).
- affine: L_t − I and t_t quantised with steps Δ_c·α/r and Δ_c·α (r the reference's RMS radius).
The rate is the empirical entropy of the predicted integers (spatial over the mesh for bases and
mean, temporal for coefficients and affine), which the ANS stage (``_range_coder``) codes within
a few percent; the distortion is the exact KG of the dequantised reconstruction.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from . import _predict as P

AFFINE_ALPHA = 0.25
E_SCALE = 8.0  # σ exponents in 1/8 octaves


@dataclasses.dataclass(frozen=True, eq=False)
class Analysis:
    """Everything the search reuses across step sizes."""

    x: np.ndarray  # float64 [F, V, 3]
    affine: np.ndarray | None  # float64 [F, 3, 4] unquantised
    radius: float
    y: np.ndarray  # normalised frames (unquantised affine) [F, V, 3]
    mean: np.ndarray  # [V, 3]
    svd: tuple  # per axis (U [F, r], s [r], Vt [r, V])
    levels: P.Levels | None
    denom: float  # ‖X − E(X)‖_F


@dataclasses.dataclass(frozen=True, eq=False)
class Plan:
    """Integers and steps of one encode (what the file stores)."""

    step_c: float
    step_b: float
    step_m: float
    q_mean: np.ndarray  # int64 [V, 3]
    q_bases: tuple  # per axis int64 [k, V]
    e_sigma: tuple  # per axis int64 [k]
    q_coeffs: tuple  # per axis int64 [F, k]
    q_affine: np.ndarray | None  # int64 [F, 12]
    steps_affine: tuple[float, float]


def analyse(frames: np.ndarray, faces: np.ndarray | None, *, affine: bool) -> Analysis:
    x = np.asarray(frames, dtype=np.float64)
    f, v, _ = x.shape
    ref = x.mean(0)
    radius = float(np.sqrt(((ref - ref.mean(0)) ** 2).sum(1).mean())) or 1.0
    a = _fit_affine(x, ref) if affine else None
    y = _normalise(x, a) if affine else x
    mean = y.mean(0)
    svd = tuple(_svd(y[:, :, i] - mean[:, i]) for i in range(3))
    levels = P.mesh_levels(faces, v) if faces is not None else None
    denom = float(np.linalg.norm(x - x.mean(1, keepdims=True)))
    return Analysis(x, a, radius, y, mean, svd, levels, denom)


def _fit_affine(x, ref):
    c = ref.mean(0)
    h = np.concatenate([ref - c, np.ones((ref.shape[0], 1))], 1)
    sol = np.linalg.solve(h.T @ h, np.einsum("vi,fvj->fij", h, x))  # F×4×3
    lin = sol[:, :3, :].transpose(0, 2, 1)
    trans = sol[:, 3, :] - lin @ c
    return np.concatenate([lin, trans[:, :, None]], 2)


def _normalise(x, a):
    # Row-vector form: Y_t = (X_t − t_t) L_t⁻ᵀ, one 3×3 inverse per frame.
    return np.matmul(x - a[:, None, :, 3], np.linalg.inv(a[:, :, :3]).transpose(0, 2, 1))


def _svd(yc):
    f, v = yc.shape
    if f <= v:
        w, u = np.linalg.eigh(yc @ yc.T)
        w, u = w[::-1], u[:, ::-1]
        s = np.sqrt(np.clip(w, 0, None))
        keep = s > max(s[0] * 1e-10, 1e-300) if s.size else s > 0
        u, s = u[:, keep], s[keep]
        vt = (u.T @ yc) / s[:, None]
    else:
        u, s, vt = np.linalg.svd(yc, full_matrices=False)
        keep = s > max(s[0] * 1e-10, 1e-300) if s.size else s > 0
        u, s, vt = u[:, keep], s[keep], vt[keep]
    return u, s, vt


def quantise(an: Analysis, *, step: float, ratio: float, kappa: float) -> tuple[Plan, np.ndarray]:
    """Quantise at coefficient step `step`, basis step ratio·step, bases with σ ≥ κ·step.

    Returns the plan and the reconstruction float64 [F, V, 3].
    """
    f, v, _ = an.x.shape
    step_c, step_b, step_m = step, step * ratio, step / np.sqrt(f)
    if an.affine is not None:
        sl, st = step * AFFINE_ALPHA / an.radius, step * AFFINE_ALPHA
        lin = an.affine[:, :, :3] - np.eye(3)
        qa = np.concatenate([np.rint(lin.reshape(f, 9) / sl), np.rint(an.affine[:, :, 3] / st)], 1).astype(np.int64)
        a_hat = np.concatenate([qa[:, :9].reshape(f, 3, 3) * sl + np.eye(3), (qa[:, 9:] * st)[:, :, None]], 2)
        y = _normalise(an.x, a_hat)
    else:
        qa, a_hat, y, sl, st = None, None, an.x, 0.0, 0.0
    q_mean = np.rint(an.mean / step_m).astype(np.int64)
    m_hat = q_mean * step_m
    y_hat = np.empty_like(y)
    q_bases, e_sigma, q_coeffs = [], [], []
    for i, (u, s, vt) in enumerate(an.svd):
        k = int(np.sum(s >= kappa * step))
        yc = y[:, :, i] - m_hat[:, i]
        qb = np.rint(s[:k, None] * vt[:k] / step_b).astype(np.int64)
        e = np.rint(E_SCALE * np.log2(np.maximum(s[:k], step_b) / step_b)).astype(np.int64)
        b_hat = qb * (step_b / (2.0 ** (e / E_SCALE) * step_b))[:, None]
        live = np.any(qb != 0, axis=1)
        c = np.zeros((f, k))
        if live.any():
            bl = b_hat[live]
            c[:, live] = np.linalg.solve(bl @ bl.T, bl @ yc.T).T
        qc = np.rint(c / step_c).astype(np.int64)
        y_hat[:, :, i] = m_hat[:, i] + (qc * step_c) @ b_hat
        q_bases.append(qb)
        e_sigma.append(e)
        q_coeffs.append(qc)
    if a_hat is not None:
        x_hat = np.matmul(y_hat, a_hat[:, :, :3].transpose(0, 2, 1)) + a_hat[:, None, :, 3]
    else:
        x_hat = y_hat
    plan = Plan(step_c, step_b, step_m, q_mean, tuple(q_bases), tuple(e_sigma), tuple(q_coeffs), qa, (sl, st))
    return plan, x_hat


def blocks(plan: Plan, levels: P.Levels | None) -> list[np.ndarray]:
    """The predicted integer blocks in coding order (one context each)."""
    out = []
    if levels is not None:
        mean_r = P.spatial_residual(plan.q_mean, levels)
    else:
        mean_r = P.delta_residual(plan.q_mean)
    out += [mean_r[:, i] for i in range(3)]
    for qb, e, qc in zip(plan.q_bases, plan.e_sigma, plan.q_coeffs):
        if qb.shape[0] == 0:
            continue
        out.append(e)
        if levels is not None:
            br = P.spatial_residual(qb.T, levels).T
        else:
            br = P.delta_residual(qb[:, P.morton_order(plan.q_mean)], axis=1)
        out += list(br)
        out += list(P.delta_residual(qc).T)
    if plan.q_affine is not None:
        d = P.delta_residual(plan.q_affine)
        out += [d[:, :9], d[:, 9:]]
    return out


def entropy_bits(blocks_: list[np.ndarray]) -> float:
    """Empirical zeroth-order entropy of each block plus ~2 header bytes per block."""
    bits = 0.0
    for b in blocks_:
        b = np.asarray(b).ravel()
        bits += 16
        if b.size:
            _, counts = np.unique(b, return_counts=True)
            p = counts / b.size
            bits -= float(counts @ np.log2(p))
    return bits
