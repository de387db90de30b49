"""Smooth skinning decomposition: a vertex animation as bones, sparse convex weights, transforms.

Le & Deng 2012, "Smooth Skinning Decomposition with Rigid Bones" (SSDR), ACM TOG 31(6):199;
its production implementation is Dem Bones (Le & Hodgins, Electronic Arts 2019,
github.com/electronicarts/dem-bones), the peer of `benchmarks/skinning.py`.

Frame t of the model is linear blend skinning (LBS) of a rest pose p_v:
x_tv = Σ_k w_vk (R_{t,b} p_v + τ_{t,b}), b = indices[v, k]. `skin_decompose` alternates
(a) the transforms with the weights fixed and (b) the weights with the transforms fixed
(`_skinning_weights`), from bones found by clustering vertex trajectories.

The transform step needs no pass over the vertices per bone: with Z_v ∈ R^{4B} holding
w_vb p̃_v (p̃ = (p, 1)) and 𝕄_t = [M_t1 … M_tB] the bones' 3×4 matrices, a frame's error is
Σ_v ‖𝕄_t Z_v − x_tv‖² = tr(𝕄_t S 𝕄_tᵀ) − 2 tr(𝕄_t T_t) + const with S = Σ_v Z_v Z_vᵀ
[4B, 4B] (shared by all frames) and T_t = Σ_v Z_v x_tvᵀ [4B, 3]. Affine bones are then one
Cholesky solve for every bone and frame; rigid bones are SSDR's per-bone weighted Procrustes
(closed form: Horn's quaternion method, a 4×4 top eigenvector by power iteration), vmapped
over bones × frames for the hard clusters of the initialisation (where bones share no
vertex) and run as Gauss–Seidel sweeps over the bones, vmapped over frames, once weights
overlap (Jacobi updates of bones that share vertices need not descend). An optional joint
refinement per frame runs
Levenberg–Marquardt (`optimistix`, matrix-free normal CG) on all rigid transforms at once, on
the residual Lᵀ(𝕄_t − 𝕄*_t)ᵀ (S = LLᵀ, 𝕄*_t = S⁻¹T_t the frame's affine optimum), whose
squared norm is the frame's error above E(𝕄*_t): 12B residuals for 6B unknowns, whatever V is.
Off by default: after the sweeps it lowered horse-gallop's KG by 1e-5 relative.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._types import ArrayLike
from . import _skinning_weights as _w


@dataclasses.dataclass(frozen=True, eq=False)
class Skinning:
    """Linear blend skinning of B bones with K influences per vertex, over F frames.

    Attributes:
        rest: float [V, 3], the rest (bind) pose.
        indices: int32 [V, K], the bone of each influence (static in the pytree).
        weights: float [V, K], ≥ 0, each row summing to 1, unused slots 0.
        rotations: float [F, B, 3, 3], each bone's rotation (rigid: orthonormal, det +1; the
            affine option stores a general 3×3 matrix).
        translations: float [F, B, 3].

    Frame t, vertex v: Σ_k weights[v, k] (rotations[t, b] @ rest[v] + translations[t, b]),
    b = indices[v, k] (`skin_frames`). A JAX pytree: the float arrays are leaves.
    """

    rest: Float[ArrayLike, "V 3"]
    indices: Int[np.ndarray, "V K"]
    weights: Float[ArrayLike, "V K"]
    rotations: Float[ArrayLike, "F B 3 3"]
    translations: Float[ArrayLike, "F B 3"]

    @property
    def n_bones(self) -> int:
        return int(np.shape(self.rotations)[1])

    @property
    def influences(self) -> int:
        return int(np.shape(self.indices)[1])

    def quaternions(self) -> Float[Array, "F B 4"]:
        """Unit quaternions (w, x, y, z) [F, B, 4] of the rotations (`rotation_quaternions`)."""
        return rotation_quaternions(self.rotations)


class _Indices:
    """The static part of a flattened Skinning: equal when the index arrays are equal."""

    __slots__ = ("indices",)

    def __init__(self, indices: np.ndarray):
        self.indices = indices

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, _Indices):
            return NotImplemented
        return self.indices is other.indices or np.array_equal(self.indices, other.indices)

    def __hash__(self) -> int:
        return hash(np.shape(self.indices))


def _flatten(s: Skinning):
    return (s.rest, s.weights, s.rotations, s.translations), _Indices(s.indices)


def _unflatten(static: _Indices, leaves) -> Skinning:
    # Not through __init__: under a transformation the leaves are tracers or placeholders.
    s = object.__new__(Skinning)
    for name, value in zip(("rest", "weights", "rotations", "translations"), leaves):
        object.__setattr__(s, name, value)
    object.__setattr__(s, "indices", static.indices)
    return s


jax.tree_util.register_pytree_node(Skinning, _flatten, _unflatten)


def _dense_weights(indices: np.ndarray, weights: Array, n_bones: int) -> Float[Array, "V B"]:
    v = np.arange(np.shape(indices)[0])[:, None]
    return jnp.zeros((np.shape(indices)[0], n_bones), weights.dtype).at[v, indices].add(weights)


def _stack_transforms(rotations: Array, translations: Array) -> Float[Array, "F B 3 4"]:
    return jnp.concatenate([rotations, translations[..., None]], axis=-1)


@jax.jit
def skin_frames(skinning: Skinning) -> Float[Array, "F V 3"]:
    """The frames [F, V, 3] of a `Skinning` (linear blend skinning); jit-compiled,
    differentiable in rest, weights, rotations and translations."""
    rest = jnp.asarray(skinning.rest)
    dtype = jnp.result_type(rest, skinning.weights, skinning.rotations, skinning.translations)
    rest = rest.astype(dtype)
    rotations = jnp.asarray(skinning.rotations, dtype)
    translations = jnp.asarray(skinning.translations, dtype)
    n_frames, n_bones = rotations.shape[:2]
    dense = _dense_weights(skinning.indices, jnp.asarray(skinning.weights, dtype), n_bones)
    z = (dense[:, :, None] * _w.homogeneous(rest)[:, None, :]).reshape(rest.shape[0], -1)
    m = _stack_transforms(rotations, translations)  # [F, B, 3, 4]
    flat = m.transpose(1, 3, 0, 2).reshape(4 * n_bones, 3 * n_frames)
    return (z @ flat).reshape(rest.shape[0], n_frames, 3).transpose(1, 0, 2)


@jax.jit
def rotation_quaternions(rotations: Float[ArrayLike, "F B 3 3"]) -> Float[Array, "F B 4"]:
    """Unit quaternions (w, x, y, z) [F, B, 4] of rotation matrices [F, B, 3, 3].

    The convention of `apca.quaternion_matrices` (R = I + 2[[−(y²+z²), xy−wz, xz+wy], …]).
    Signs follow time: frame 0 has w ≥ 0 and each later quaternion lies in the hemisphere of
    the previous frame's, so a track has no ±q jumps (what a time predictor needs). A
    non-orthonormal matrix gives the quaternion of its nearest rotation's largest component
    branch (Shepperd 1978), normalised.
    """
    r = jnp.asarray(rotations)
    m00, m01, m02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    m10, m11, m12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    m20, m21, m22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    # The four Shepperd candidates, each scaled by 4 × its largest component.
    cands = jnp.stack(
        [
            jnp.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),
            jnp.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
            jnp.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
            jnp.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # [..., 4, 4]
    diag = jnp.stack([m00 + m11 + m22, m00, m11, m22], -1)
    pick = jnp.argmax(diag, -1)
    q = jnp.take_along_axis(cands, pick[..., None, None], -2)[..., 0, :]
    norm = jnp.sqrt(jnp.sum(q * q, -1, keepdims=True))
    q = jnp.where(norm > 0, q / jnp.where(norm > 0, norm, 1.0), jnp.array([1.0, 0, 0, 0], q.dtype))
    q = q * jnp.where(q[..., :1] < 0, -1.0, 1.0)
    if q.ndim < 3:
        return q
    dots = jnp.sum(q[1:] * q[:-1], -1)
    flips = jnp.cumprod(jnp.where(dots < 0, -1.0, 1.0).astype(q.dtype), axis=0)
    return q.at[1:].multiply(flips[..., None])


# ---- the transform step ----------------------------------------------------------------------


def _statistics(
    dense: Float[Array, "V B"], rest: Float[Array, "V 3"], frames: Float[Array, "F V 3"]
) -> tuple[Float[Array, "N N"], Float[Array, "F N 3"]]:
    n_frames, n_vertices = frames.shape[:2]
    z = (dense[:, :, None] * _w.homogeneous(rest)[:, None, :]).reshape(n_vertices, -1)
    s = z.T @ z
    x = frames.transpose(1, 0, 2).reshape(n_vertices, 3 * n_frames)
    t = (z.T @ x).reshape(-1, n_frames, 3).transpose(1, 0, 2)
    return s, t


def _with_ridge(s: Array, t: Array, previous: Array) -> tuple[Array, Array]:
    """Add ε‖M − M_prev‖²: a bone without vertices keeps its transforms; S stays definite."""
    n = s.shape[0]
    eps = 1e-7 * jnp.maximum(jnp.trace(s) / n, jnp.finfo(s.dtype).tiny) + jnp.finfo(s.dtype).tiny
    prev = previous.transpose(0, 1, 3, 2).reshape(previous.shape[0], n, 3)  # [F, 4B, 3]
    return s + eps * jnp.eye(n, dtype=s.dtype), t + eps * prev


def _quaternion_matrix(q: Float[Array, " 4"]) -> Float[Array, "3 3"]:
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )


def _best_rotation(
    k: Float[Array, "3 3"], start: Float[Array, "3 3"], *, squarings: int = 10
) -> Float[Array, "3 3"]:
    """argmax over rotations R of tr(R k), by Horn's (1987) quaternion method: the top
    eigenvector of a symmetric 4×4 N(k), by power iteration, i.e. 2^squarings powers of
    N + σI (σ from Gershgorin, so it is positive semi-definite) applied to the warm start's
    quaternion. Always a proper rotation (the reflection-fixed SVD's answer); elementwise
    arithmetic that vmaps to a few fused loops, where a batch of 3×3 LAPACK SVDs costs ~8×
    more on CPU. An ill-determined rotation (vertices on a line) stays near `start`."""
    (sxx, sxy, sxz), (syx, syy, syz), (szx, szy, szz) = k[0], k[1], k[2]
    n = jnp.stack(
        [
            jnp.stack([sxx + syy + szz, syz - szy, szx - sxz, sxy - syx]),
            jnp.stack([syz - szy, sxx - syy - szz, sxy + syx, szx + sxz]),
            jnp.stack([szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy]),
            jnp.stack([sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz]),
        ]
    )
    diag = jnp.diagonal(n)
    shift = jnp.maximum(-jnp.min(diag + jnp.abs(diag) - jnp.sum(jnp.abs(n), 1)), 0.0)
    a = n + shift * jnp.eye(4, dtype=k.dtype)
    for _ in range(squarings):
        a = a @ a
        tr = jnp.trace(a)
        a = a / jnp.where(tr > 0, tr, 1.0)
    q = a @ rotation_quaternions(start[None, None])[0, 0]
    # A start orthogonal to the top eigenvector: fall back to its largest column.
    q = jnp.where(jnp.linalg.norm(q) > 1e-4, q, a[:, jnp.argmax(jnp.diagonal(a))])
    return _quaternion_matrix(q / jnp.maximum(jnp.linalg.norm(q), jnp.finfo(k.dtype).tiny))


def _procrustes(
    block: Float[Array, "4 4"], cross: Float[Array, "4 3"], previous: Float[Array, "3 4"]
) -> Float[Array, "3 4"]:
    """argmin over [R | τ] (R a rotation) of tr(M block Mᵀ) − 2 tr(M cross): weighted Kabsch."""
    a, s = block[:3, 3], block[3, 3]
    cp, ct = cross[:3], cross[3]
    safe = jnp.where(s > 0, s, 1.0)
    k = cp - a[:, None] * ct[None, :] / safe
    r = _best_rotation(k, previous[:, :3])
    tau = (ct - r @ a) / safe
    ok = (s > 0) & jnp.all(jnp.isfinite(r)) & jnp.all(jnp.isfinite(tau))
    return jnp.where(ok, jnp.concatenate([r, tau[:, None]], 1), previous)


def _rigid_sweeps(
    s: Float[Array, "N N"],
    t: Float[Array, "F N 3"],
    transforms: Float[Array, "F B 3 4"],
    *,
    sweeps: int,
) -> Float[Array, "F B 3 4"]:
    """Gauss–Seidel sweeps of per-bone weighted Procrustes (SSDR §4.2), vmapped over frames:
    bone b's cross term uses the other bones' newest transforms."""
    n_frames, n_bones = transforms.shape[:2]
    s4 = s.reshape(n_bones, 4, n_bones, 4).transpose(0, 2, 1, 3)  # [B, B, 4, 4]
    t4 = t.reshape(n_frames, n_bones, 4, 3)
    update = jax.vmap(_procrustes, in_axes=(None, 0, 0))

    def bone_step(i, m):
        b = i % n_bones
        row = s4[b]  # [B, 4, 4]
        cross = (
            t4[:, b]
            - jnp.einsum("cjk,fcik->fji", row, m)
            + jnp.einsum("jk,fik->fji", row[b], m[:, b])
        )
        return m.at[:, b].set(update(row[b], cross, m[:, b]))

    return jax.lax.fori_loop(0, sweeps * n_bones, bone_step, transforms)


def _independent_procrustes(
    s: Float[Array, "N N"], t: Float[Array, "F N 3"], transforms: Float[Array, "F B 3 4"]
) -> Float[Array, "F B 3 4"]:
    """Every bone's weighted Procrustes at once, vmapped over bones × frames: exact when no
    vertex has two bones (the hard clusters of the initialisation)."""
    n_frames, n_bones = transforms.shape[:2]
    s4 = s.reshape(n_bones, 4, n_bones, 4)
    own = s4[jnp.arange(n_bones), :, jnp.arange(n_bones), :]  # [B, 4, 4]
    t4 = t.reshape(n_frames, n_bones, 4, 3)
    update = jax.vmap(jax.vmap(_procrustes), in_axes=(None, 0, 0))
    return update(own, t4, transforms)


def _affine_solve(s: Array, t: Array) -> Float[Array, "F B 3 4"]:
    n_frames = t.shape[0]
    n_bones = s.shape[0] // 4
    factor = jax.scipy.linalg.cho_factor(s)
    rhs = t.transpose(1, 0, 2).reshape(s.shape[0], 3 * n_frames)
    sol = jax.scipy.linalg.cho_solve(factor, rhs).reshape(n_bones, 4, n_frames, 3)
    return sol.transpose(2, 0, 3, 1)  # [F, B, 3, 4]


def _exp_so3(w: Float[Array, "... 3"]) -> Float[Array, "... 3 3"]:
    """Rodrigues' formula with its small-angle series (finite value and gradient at 0)."""
    theta2 = jnp.sum(w * w, -1)
    small = theta2 < 1e-6
    theta = jnp.sqrt(jnp.where(small, 1.0, theta2))
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(theta) / theta)
    b = jnp.where(
        small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(theta)) / jnp.where(small, 1.0, theta2)
    )
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    zero = jnp.zeros_like(x)
    k = jnp.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(w.shape[:-1] + (3, 3))
    eye = jnp.eye(3, dtype=w.dtype)
    return eye + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _refine_rigid(
    s: Float[Array, "N N"],
    t: Float[Array, "F N 3"],
    transforms: Float[Array, "F B 3 4"],
    *,
    max_steps: int,
) -> Float[Array, "F B 3 4"]:
    """Joint Levenberg–Marquardt refinement of every bone's rotation and translation, per frame.

    Unknowns per frame: a rotation increment ω_b (R_b ← R_b exp([ω_b]×)) and a translation
    per bone. With M* = S⁻¹T the frame's unconstrained (affine) optimum and S = LLᵀ, the
    frame's error is E(M*) + ‖Lᵀ(𝕄 − 𝕄*)ᵀ‖²: the residual is a difference of nearby
    transforms, not of large sums, so float32 resolves it.
    """
    import optimistix as optx

    n_frames, n_bones = transforms.shape[:2]
    chol = jnp.linalg.cholesky(s)
    factor = (chol, True)
    rhs = t.transpose(1, 0, 2).reshape(s.shape[0], 3 * n_frames)
    best = jax.scipy.linalg.cho_solve(factor, rhs).reshape(-1, n_frames, 3).transpose(1, 0, 2)

    def rigid(m0, y):
        r = m0[:, :, :3] @ _exp_so3(y[:, :3])
        return jnp.concatenate([r, (m0[:, :, 3] + y[:, 3:])[..., None]], -1)

    def residual(y, args):
        m0, optimum = args
        m = rigid(m0, y).transpose(0, 2, 1).reshape(4 * n_bones, 3)
        return chol.T @ (m - optimum)

    import lineax as lx

    solver = optx.LevenbergMarquardt(
        rtol=1e-5, atol=1e-8, linear_solver=lx.NormalCG(rtol=1e-5, atol=1e-8, max_steps=30)
    )

    def one(m0, optimum):
        y0 = jnp.zeros((n_bones, 6), s.dtype)
        sol = optx.least_squares(
            residual, solver, y0, args=(m0, optimum), max_steps=max_steps, throw=False
        )
        before = jnp.sum(residual(y0, (m0, optimum)) ** 2)
        after = jnp.sum(residual(sol.value, (m0, optimum)) ** 2)
        good = jnp.isfinite(after) & (after <= before)
        return jnp.where(good, rigid(m0, sol.value), m0)

    return jax.vmap(one)(transforms, best)


def _fit_transforms(
    dense: Array,
    rest: Array,
    frames: Array,
    previous: Array,
    *,
    affine: bool,
    sweeps: int,
    refine_steps: int,
    hard: bool = False,
) -> Array:
    s, t = _statistics(dense, rest, frames)
    s, t = _with_ridge(s, t, previous)
    if affine:
        return _affine_solve(s, t)
    if hard:
        m = _independent_procrustes(s, t, previous)
    else:
        m = _rigid_sweeps(s, t, previous, sweeps=sweeps)
    if refine_steps:
        m = _refine_rigid(s, t, m, max_steps=refine_steps)
    return m


# ---- the driver ------------------------------------------------------------------------------


def _check(frames, faces, n_bones, influences, iterations, transforms, smoothness, rest):
    if frames.ndim != 3 or frames.shape[2] != 3 or frames.shape[0] < 1 or frames.shape[1] < 1:
        raise ValueError(f"frames must be [F, V, 3] with F, V >= 1, got shape {frames.shape}")
    if not np.all(np.isfinite(frames)):
        raise ValueError("frames must be finite (found NaN or Inf)")
    n_vertices = frames.shape[1]
    if not isinstance(n_bones, (int, np.integer)) or not 1 <= n_bones <= n_vertices:
        raise ValueError(f"n_bones must be an integer in 1..{n_vertices} (V), got {n_bones!r}")
    if not isinstance(influences, (int, np.integer)) or not 1 <= influences <= 8:
        raise ValueError(f"influences must be an integer in 1..8, got {influences!r}")
    if not isinstance(iterations, (int, np.integer)) or iterations < 0:
        raise ValueError(f"iterations must be an integer >= 0, got {iterations!r}")
    if transforms not in ("rigid", "affine"):
        raise ValueError(f"transforms must be 'rigid' or 'affine', got {transforms!r}")
    if not np.isfinite(smoothness) or smoothness < 0:
        raise ValueError(f"smoothness must be a finite number >= 0, got {smoothness!r}")
    if faces is not None:
        faces = np.asarray(faces)
        if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
            raise ValueError(f"faces must be int [T, 3], got {faces.dtype} {faces.shape}")
        if faces.size and not 0 <= faces.min() <= faces.max() < n_vertices:
            raise ValueError(f"faces must index vertices 0..{n_vertices - 1}")
    if rest is not None and np.shape(rest) != (n_vertices, 3):
        raise ValueError(f"rest must be [V, 3] = ({n_vertices}, 3), got {np.shape(rest)}")


def skin_decompose(
    frames: ArrayLike,
    *,
    faces: ArrayLike | None = None,
    n_bones: int,
    influences: int = 4,
    iterations: int = 20,
    transforms: str = "rigid",
    smoothness: float = 1e-4,
    smooth_step: float = 1.0,
    rest: ArrayLike | None = None,
    init_iterations: int = 10,
    transform_sweeps: int = 1,
    refine_steps: int = 0,
    candidates: int = 8,
    weight_iterations: int = 30,
    seed: int = 0,
) -> Skinning:
    """Linear blend skinning [`Skinning`] that reproduces an animation (SSDR / Dem Bones).

    Args:
        frames: [F, V, 3] vertex positions (float32 or float64).
        faces: int [T, 3] triangles; with them the weights are smoothed over the mesh
            (Dem Bones' Laplacian term), without them they are not.
        n_bones: bones B, 1 ≤ B ≤ V, e.g. 24.
        influences: non-zero weights per vertex K, 1 to 8, e.g. 4.
        iterations: alternations of transforms and weights, ≥ 0, e.g. 20.
        transforms: "rigid" (rotation + translation per bone and frame) or "affine"
            (a general 3×4 matrix: lower error, no longer a skeleton).
        smoothness: weight-smoothness strength λ' ≥ 0 (Dem Bones' `weightsSmooth`, e.g. 1e-4;
            λ = λ' · tr(G)/B per vertex in the normalised frame) — 0 turns it off.
        smooth_step: Dem Bones' `weightsSmoothStep`, e.g. 1.0: the smoothed target
            w̃ = (I + step·L)⁻¹ w.
        rest: [V, 3] rest pose; default frame 0.
        init_iterations: rigid-clustering rounds of the initial bones, e.g. 10.
        transform_sweeps: Gauss–Seidel Procrustes sweeps per transform step, e.g. 1.
        refine_steps: Levenberg–Marquardt steps of the joint rigid refinement after the
            last weight update, e.g. 10; default 0 (off): after the sweeps it lowered
            horse-gallop's KG by 1e-5 relative (benchmarks/results/skinning.txt).
        candidates: bones considered per vertex before the K are kept, e.g. 8.
        weight_iterations: projected-gradient iterations of the candidate QP, e.g. 30.
        seed: seed of the k-means initialisation.

    Returns:
        A `Skinning` with NumPy arrays in the frames' float dtype (float32 unless x64
        float64 frames), indices int32 sorted by decreasing weight.
    """
    frames_np = np.asarray(frames)
    _check(frames_np, faces, n_bones, influences, iterations, transforms, smoothness, rest)
    dtype = jnp.float64 if frames_np.dtype == np.float64 and jax.config.x64_enabled else jnp.float32
    n_frames, n_vertices = frames_np.shape[:2]
    rest_np = frames_np[0] if rest is None else np.asarray(rest)
    # Work centred on the rest pose's centroid and scaled to unit extent, so the sufficient
    # statistics (sums of p̃ p̃ᵀ) stay well conditioned in float32 far from the origin.
    centre = rest_np.astype(np.float64).mean(0)
    lo, hi = frames_np.min((0, 1)).astype(np.float64), frames_np.max((0, 1)).astype(np.float64)
    scale = float(np.linalg.norm(hi - lo)) or 1.0
    x = jnp.asarray((frames_np - centre) / scale, dtype)
    p = jnp.asarray((rest_np - centre) / scale, dtype)
    affine = transforms == "affine"
    edges = None
    if faces is not None and smoothness > 0 and np.size(faces):
        edges = jnp.asarray(_w.mesh_edges(np.asarray(faces), n_vertices))

    dense, m = _decompose(
        x,
        p,
        edges,
        jax.random.PRNGKey(seed),
        jnp.asarray(smoothness, dtype),
        jnp.asarray(smooth_step, dtype),
        n_bones=n_bones,
        influences=min(influences, n_bones),
        iterations=iterations,
        affine=affine,
        init_iterations=init_iterations,
        sweeps=transform_sweeps,
        refine_steps=refine_steps if not affine else 0,
        candidates=max(candidates, influences),
        weight_iterations=weight_iterations,
    )
    return _result(dense, m, rest_np, centre, scale, influences, dtype)


@functools.partial(
    jax.jit,
    static_argnames=(
        "n_bones",
        "influences",
        "iterations",
        "affine",
        "init_iterations",
        "sweeps",
        "refine_steps",
        "candidates",
        "weight_iterations",
    ),
)
def _decompose(
    x: Float[Array, "F V 3"],
    p: Float[Array, "V 3"],
    edges: Int[Array, "E 2"] | None,
    key: Array,
    smoothness: Float[Array, ""],
    smooth_step: Float[Array, ""],
    *,
    n_bones: int,
    influences: int,
    iterations: int,
    affine: bool,
    init_iterations: int,
    sweeps: int,
    refine_steps: int,
    candidates: int,
    weight_iterations: int,
) -> tuple[Float[Array, "V B"], Float[Array, "F B 3 4"]]:
    """The whole alternation as one program: initial bones, then transforms ↔ weights."""
    n_frames = x.shape[0]
    eye = jnp.concatenate([jnp.eye(3, dtype=x.dtype), jnp.zeros((3, 1), x.dtype)], 1)
    m = jnp.broadcast_to(eye, (n_frames, n_bones, 3, 4))
    labels, m = _initial_bones(x, p, m, key, n_bones=n_bones, rounds=init_iterations)
    dense = jax.nn.one_hot(labels, n_bones, dtype=x.dtype)
    if affine:
        m = _fit_transforms(dense, p, x, m, affine=True, sweeps=1, refine_steps=0)

    def alternate(_, state):
        dense, m = state
        _, cand, gram, power = _w.vertex_problems(m, p, x, dense, candidates=candidates)
        target = dense if edges is None else _w.smooth_weights(dense, edges, smooth_step)
        dense = _w.solve_weights(
            cand,
            gram,
            power,
            dense,
            target,
            smoothness,
            influences=influences,
            maxiter=weight_iterations,
        )
        m = _fit_transforms(dense, p, x, m, affine=affine, sweeps=sweeps, refine_steps=0)
        return dense, m

    dense, m = jax.lax.fori_loop(0, iterations, alternate, (dense, m))
    if refine_steps:
        m = _fit_transforms(dense, p, x, m, affine=False, sweeps=1, refine_steps=refine_steps)
    return dense, m


def _initial_bones(
    x: Array, p: Array, m: Array, key: Array, *, n_bones: int, rounds: int
) -> tuple[Array, Array]:
    """SSDR §4.1: k-means on trajectories, then rigid clustering rounds (fit each cluster's
    rigid transforms, move each vertex to the bone that reproduces it best)."""
    n_frames, n_vertices = x.shape[:2]
    stride = max(1, n_frames // 64)
    features = (x[::stride] - p[None]).transpose(1, 0, 2).reshape(n_vertices, -1)
    features = jnp.concatenate([features, p], 1)
    labels = _w.kmeans(features, key, n_clusters=n_bones)

    def round_(state):
        labels, m, _, i = state
        dense = jax.nn.one_hot(labels, n_bones, dtype=x.dtype)
        m = _fit_transforms(dense, p, x, m, affine=False, sweeps=1, refine_steps=0, hard=True)
        errors = _w.bone_errors(m, p, x)
        new = _w.reseed_empty(jnp.argmin(errors, 1), jnp.min(errors, 1), n_bones)
        return new, m, jnp.any(new != labels), i + 1

    def more(state):
        return state[2] & (state[3] < rounds)

    labels, m, _, _ = jax.lax.while_loop(more, round_, (labels, m, jnp.asarray(True), 0))
    dense = jax.nn.one_hot(labels, n_bones, dtype=x.dtype)
    m = _fit_transforms(dense, p, x, m, affine=False, sweeps=1, refine_steps=0, hard=True)
    return labels, m


def _result(dense, m, rest_np, centre, scale, influences, dtype) -> Skinning:
    k = min(influences, dense.shape[1])
    w, idx = jax.lax.top_k(dense, k)
    w = jnp.maximum(w, 0.0)
    total = jnp.sum(w, 1, keepdims=True)
    w = jnp.where(total > 0, w / jnp.where(total > 0, total, 1.0), jnp.eye(1, k, dtype=w.dtype))
    out = np.dtype(dtype)
    r = np.asarray(m[..., :3], np.float64)
    tau = np.asarray(m[..., 3], np.float64) * scale + centre - np.einsum("fbij,j->fbi", r, centre)
    if k < influences:  # fewer bones than influences: pad with unused slots
        pad = influences - k
        idx = jnp.concatenate([idx, jnp.zeros((idx.shape[0], pad), idx.dtype)], 1)
        w = jnp.concatenate([w, jnp.zeros((w.shape[0], pad), w.dtype)], 1)
    return Skinning(
        rest=np.asarray(rest_np, out),
        indices=np.asarray(idx, np.int32),
        weights=np.asarray(w, out),
        rotations=r.astype(out),
        translations=tau.astype(out),
    )
