"""Joint refinement of each frame's affine A_t and coefficients c_t with the bases fixed
(DESIGN.md §3, thesis §5.4): minimise ‖X_t − A_t(M + Σ_i c_{t,i} B_i)‖² per frame by
Levenberg–Marquardt (optimistix) on A_t, vmapped over frames, alternating with exact c_t. The encoder alternates it with
re-estimating the bases: refine the track → renormalise → PCA again.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx


@functools.partial(jax.jit, static_argnames=("steps",))
def _refine_affine(x, y, lin, trans, *, steps):
    def residual(params, data):
        lin_t, trans_t = params
        frame, y_t = data
        return (y_t @ lin_t.T + trans_t - frame).ravel()

    def one(frame, y_t, lin_t, trans_t):
        solver = optx.LevenbergMarquardt(rtol=1e-7, atol=1e-9)
        return optx.least_squares(residual, solver, (lin_t, trans_t), args=(frame, y_t), max_steps=steps, throw=False).value

    return jax.vmap(one)(x, y, lin, trans)


def refine_track(x: np.ndarray, mean: np.ndarray, bases, affine: np.ndarray, coeffs, *, steps: int = 8, rounds: int = 2):
    """Refined (affine [F, 3, 4], coeffs per axis) from a starting point; bases and mean fixed.

    Alternates LM on each frame's 12 affine parameters (vmapped over frames) with the exact
    least-squares coefficients for that affine: the joint Jacobian of (A_t, c_t) is
    3V × (12 + Σk) per frame, too large to factor per LM step on these clips.
    x float [F, V, 3]; mean [V, 3]; bases per axis [k_a, V]; affine [F, 3, 4]; coeffs per axis [F, k_a].
    """
    a = np.asarray(affine, np.float64)
    c = [np.asarray(ci, np.float64) for ci in coeffs]
    for _ in range(rounds):
        y = np.stack([mean[:, i] + c[i] @ bases[i] for i in range(3)], -1)
        lin, trans = _refine_affine(jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32), jnp.asarray(a[:, :, :3], jnp.float32),
                                    jnp.asarray(a[:, :, 3], jnp.float32), steps=steps)
        a = np.concatenate([np.asarray(lin, np.float64), np.asarray(trans, np.float64)[:, :, None]], 2)
        yn = np.matmul(x - a[:, None, :, 3], np.linalg.inv(a[:, :, :3]).transpose(0, 2, 1))
        for i in range(3):
            b = bases[i]
            if len(b):
                c[i] = np.linalg.lstsq(b @ b.T, b @ (yn[:, :, i] - mean[:, i]).T, rcond=None)[0].T
    return a, c
