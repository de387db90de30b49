"""World-space least-squares refinement of an affine track + per-axis PCA model (thesis §5.4).

The closed forms fit the track first (to a reference shape) and the PCA second (in the frames
the track normalises), so neither sees the other's error. This step minimises the decoder's
world-space error over all four parts at once,

    min ½ Σ_t ‖X_t − A_t (M + Σ_i c_{t,i} B_i)‖²   over A_t, M, B, c,

with `optimistix` (Gauss–Newton or Levenberg–Marquardt with a matrix-free truncated CG on the
Jacobian's normal equations, `lineax.Normal(lineax.CG)`, so no Jacobian is formed: each CG
step is one JVP and one VJP through `pca_frames`), from the closed form. The model's gauge
freedoms (C B = C G G⁻¹ B, mean vs translation) leave the normal equations singular but
consistent, which CG handles; the best iterate seen is returned
(`optimistix.BestSoFarLeastSquares`), so the loss never rises above the start.

based on: Lee, Kao, Tseng, Jong & Lin, "3D Animation Compression Using Affine Transformation
Matrix and Principal Component Analysis", IEICE Trans. Inf. & Syst. E90-D(7), 2007 (the model);
Nocedal & Wright, "Numerical Optimization", 2nd ed., Springer 2006, ch. 7 (L-BFGS) and ch. 10
(Gauss–Newton, Levenberg–Marquardt).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._types import ArrayLike, Frames
from ._pca import pca_frames

SOLVERS = ("gauss_newton", "levenberg_marquardt")


class Refined(NamedTuple):
    """The refined model (same shapes as the input) and the loss ½‖X − P‖² before and after."""

    mean: Float[Array, "V 3"]
    bases: tuple
    coeffs: tuple
    affine: Float[Array, "F 4 4"]
    loss_start: Float[Array, ""]
    loss_end: Float[Array, ""]


def _solver(name: str, cg_steps: int):
    import lineax as lx
    import optimistix as optx

    # Truncated CG: a fixed number of iterations and no tolerance (lineax then reports success
    # rather than failing the outer solve); each outer step only needs a descent direction.
    cg = lx.Normal(lx.CG(rtol=0.0, atol=0.0, max_steps=cg_steps))
    if name == "gauss_newton":
        inner = optx.GaussNewton(rtol=1e-9, atol=1e-12, linear_solver=cg)
    else:
        inner = optx.LevenbergMarquardt(rtol=1e-9, atol=1e-12, linear_solver=cg)
    return optx.BestSoFarLeastSquares(inner)


@functools.partial(jax.jit, static_argnames=("max_steps", "solver", "cg_steps"))
def _refine(frames, params, *, max_steps, solver, cg_steps):
    import optimistix as optx

    def residual(p, x):
        mean, bases, coeffs, top = p
        bottom = jnp.broadcast_to(jnp.eye(4, dtype=x.dtype)[3], (top.shape[0], 1, 4))
        return pca_frames(mean, bases, coeffs, jnp.concatenate([top, bottom], axis=1)) - x

    def loss(p, x):
        r = residual(p, x)
        return 0.5 * jnp.sum(r * r)

    opt = _solver(solver, cg_steps)
    sol = optx.least_squares(residual, opt, params, args=frames, max_steps=max_steps, throw=False)
    return sol.value, loss(params, frames), loss(sol.value, frames)


def refine_pca(
    frames: Frames,
    mean: Float[ArrayLike, "V 3"],
    bases: tuple,
    coeffs: tuple,
    affine: Float[ArrayLike, "F 4 4"],
    *,
    max_steps: int = 6,
    solver: str = "gauss_newton",
    cg_steps: int = 8,
) -> Refined:
    """Refine (mean, bases, coeffs, affine) to lower ½‖frames − pca_frames(...)‖² in world space.

    Args:
        frames: float [F, V, 3] targets; best centred and of unit scale (the solve runs in
            their dtype, float32 unless x64 is on).
        mean, bases, coeffs, affine: the start, as `pca_frames` takes them (bases per axis
            [k_a, V], coeffs per axis [F, k_a], affine [F, 4, 4] with last row 0 0 0 1).
        max_steps: outer solver steps, >= 1 (default 6).
        solver: "gauss_newton" (default) or "levenberg_marquardt", both matrix-free (truncated
            CG on the normal equations). (`optimistix.LBFGS` on the sum of squares made no
            progress in 16 steps on the shared clips: benchmarks/results/refine.txt.)
        cg_steps: CG iterations per Gauss–Newton / LM step, >= 1 (default 8).

    Returns:
        `Refined`: the best iterate, with loss_end ≤ loss_start. jit-compiled per shape.
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
    for name, value in (("max_steps", max_steps), ("cg_steps", cg_steps)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    x = jnp.asarray(frames)
    dtype = x.dtype
    params = (
        jnp.asarray(mean, dtype),
        tuple(jnp.asarray(b, dtype) for b in bases),
        tuple(jnp.asarray(c, dtype) for c in coeffs),
        jnp.asarray(affine, dtype)[:, :3],
    )
    (m, b, c, top), start, end = _refine(
        x, params, max_steps=max_steps, solver=solver, cg_steps=cg_steps
    )
    bottom = jnp.broadcast_to(jnp.eye(4, dtype=dtype)[3], (top.shape[0], 1, 4))
    return Refined(m, b, c, jnp.concatenate([top, bottom], axis=1), start, end)
