"""Discrete Shape Operator: per-point 2×2 shape operator from normal changes.

For a point p with unit normal n and neighbours q_j (normals n_j), let d_j be the tangent part
of q_j − p, t_j = d_j / |d_j| and Δn_j = n_j − n. Then
    normal curvature   κ_j = ⟨Δn_j, d_j⟩ / |d_j|²,
    geodesic torsion   τ_j = ⟨Δn_j, n × t_j⟩ / |d_j|.
In a tangent basis (e1, e2, e1 × e2 = n) the symmetric shape operator S is the least-squares
fit of t_jᵀ S t_j = κ_j and (n × t_j)ᵀ S t_j = τ_j over the neighbourhood (3 unknowns, 2k
equations). Its eigenvalues are the principal curvatures (positive where the surface bends
away from the normal: 1/r on a sphere of radius r with outward normals), and the feature
strength ("DSO value") is its Frobenius norm √(k1² + k2²), in 1/length.

Everything is a pure jit/vmap function of the positions and normals, so it is differentiable
in the point positions; `dso_from_points` also differentiates through the PCA normals.

Based on: thesis §3.3 (the Discrete Shape Operator).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int, Shaped

from .._types import ArrayLike
from ._normals import covariance_eigh

# Relative ridge on the 3×3 normal equations: keeps S finite for neighbourhoods whose
# directions do not span the tangent plane, and costs < 1e-6 relative elsewhere.
_RIDGE = 1e-7


class ShapeOperator(NamedTuple):
    """Per-point DSO: `S` [N, 2, 2] in the tangent basis `basis` [N, 2, 3] (rows e1, e2),
    principal curvatures `k1` ≥ `k2` [N] (1/length) and feature strength `strength` [N]."""

    S: Float[Array, "N 2 2"]
    basis: Float[Array, "N 2 3"]
    k1: Float[Array, N]
    k2: Float[Array, N]
    strength: Float[Array, N]


def _safe_sqrt(x: Array) -> Array:
    """√x with a zero (not NaN) gradient at x = 0, e.g. on planes and umbilics."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def _solve3(a: Array, b: Array) -> Array:
    """a⁻¹ b for one symmetric positive-definite 3×3 a, by the adjugate (no LAPACK call)."""
    adj = jnp.stack([jnp.cross(a[1], a[2]), jnp.cross(a[2], a[0]), jnp.cross(a[0], a[1])], axis=1)
    return adj @ b / jnp.dot(a[0], adj[:, 0])


def tangent_basis(normals: Float[ArrayLike, "*B 3"], *, xp=jnp) -> Float[ArrayLike, "*B 2 3"]:
    """Rows e1, e2 [..., 2, 3] of a right-handed tangent basis (e1 × e2 = n) of unit normals.

    normals: [..., 3] unit vectors, any leading shape. e1 is built from the world axis least
    aligned with n (never parallel to it). xp: the array namespace, e.g. jax.numpy (inside
    jit; the DSO) or numpy (host code; `reconstruct`).
    """
    axis = xp.eye(3, dtype=normals.dtype)[xp.argmin(xp.abs(normals), axis=-1)]
    e1 = xp.cross(normals, axis)
    e1 = e1 / xp.linalg.norm(e1, axis=-1, keepdims=True)
    return xp.stack([e1, xp.cross(normals, e1)], axis=-2)


def _fit_one(p: Array, n: Array, q: Array, nq: Array, valid: Array) -> tuple[Array, Array]:
    basis = tangent_basis(n)
    r = q - p
    d = r - (r @ n)[:, None] * n
    dist2 = jnp.sum(d * d, axis=1)
    scale2 = jnp.max(jnp.sum(r * r, axis=1))
    ok = valid & (dist2 > 1e-12 * scale2)
    dist2 = jnp.where(ok, dist2, 1.0)
    dist = jnp.sqrt(dist2)
    t = d / dist[:, None]
    # Neighbour normals flipped into n's hemisphere: the fit then does not depend on how the
    # global orientation treated each neighbour, only on n's own sign.
    nq = nq * jnp.where(nq @ n < 0, -1.0, 1.0)[:, None]
    dn = nq - n
    kappa = jnp.sum(dn * d, axis=1) / dist2
    tau = jnp.sum(dn * jnp.cross(n, t), axis=1) / dist
    a, b = t @ basis[0], t @ basis[1]
    rows = jnp.concatenate(
        [jnp.stack([a * a, 2 * a * b, b * b], 1), jnp.stack([-a * b, a * a - b * b, a * b], 1)]
    )
    rhs = jnp.concatenate([kappa, tau])
    w = jnp.concatenate([ok, ok]).astype(rows.dtype)
    ata = (rows * w[:, None]).T @ rows
    atb = (rows * w[:, None]).T @ rhs
    ata = ata + (_RIDGE * jnp.trace(ata) + 1e-30) * jnp.eye(3, dtype=ata.dtype)
    s = _solve3(ata, atb)
    return jnp.array([[s[0], s[1]], [s[1], s[2]]]), basis


@jax.jit
def shape_operator(
    points: Float[ArrayLike, "N 3"],
    normals: Float[ArrayLike, "N 3"],
    neighbours: Int[ArrayLike, "N k"],
    valid: Shaped[ArrayLike, "N k"] | None = None,
    at: Int[ArrayLike, M] | None = None,
) -> ShapeOperator:
    """DSO of every point from oriented unit `normals` and its `neighbours` (kNN indices).

    `valid` (optional, [N, k], nonzero = use) masks padded neighbour slots; `at` (optional,
    [M]) restricts the output to those points (e.g. the kept ones), in that order.
    """
    x = jnp.asarray(points)
    nrm = jnp.asarray(normals)
    nb = jnp.asarray(neighbours)
    mask = jnp.ones(nb.shape, bool) if valid is None else jnp.asarray(valid) != 0
    rows = jnp.arange(x.shape[0]) if at is None else jnp.asarray(at)
    nb, mask = nb[rows], mask[rows]
    S, basis = jax.vmap(_fit_one)(x[rows], nrm[rows], x[nb], nrm[nb], mask)
    half_trace = 0.5 * (S[:, 0, 0] + S[:, 1, 1])
    disc = _safe_sqrt((0.5 * (S[:, 0, 0] - S[:, 1, 1])) ** 2 + S[:, 0, 1] ** 2)
    strength = _safe_sqrt(jnp.sum(S * S, axis=(1, 2)))
    return ShapeOperator(S, basis, half_trace + disc, half_trace - disc, strength)


@jax.jit
def dso_from_points(
    points: Float[ArrayLike, "N 3"],
    neighbours: Int[ArrayLike, "N k"],
    reference_normals: Float[ArrayLike, "N 3"],
) -> ShapeOperator:
    """DSO with the normals recomputed by PCA from `points` (differentiable end to end).

    The PCA eigenvector's arbitrary sign is fixed to agree with `reference_normals` (e.g. the
    oriented normals of `estimate_normals`), which are held constant under differentiation.
    """
    _, vec = covariance_eigh(points, neighbours)
    nrm = vec[:, :, 0]
    ref = jax.lax.stop_gradient(jnp.asarray(reference_normals))
    nrm = nrm * jnp.where(jnp.sum(nrm * ref, axis=1) < 0, -1.0, 1.0)[:, None]
    return shape_operator(points, nrm, neighbours)
