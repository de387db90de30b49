"""Closed-form eigen-decomposition of batches of symmetric 3×3 matrices (Smith 1961,
"Eigenvalues of a symmetric 3×3 matrix", CACM 4(4)).

Eigenvalues from the trigonometric solution of the characteristic cubic; the eigenvector of
the smallest one as the longest cross product of two rows of A − λ0·I. Branch-free and
elementwise, so it vectorises where LAPACK's batched `eigh` loops (on the CPU here it is
about 50× faster for 32k matrices). It serves the PCA of neighbourhoods and octree cells,
where only λ and the normal are needed; `jnp.linalg.eigh` stays the reference in tests.

Both this solve and the batched `eigh` (`safe_eigh`) carry their own JVP (`jax.custom_jvp`),
with today's forward values untouched: the eigenvalue derivative vᵢᵀ dA vᵢ (first-order
perturbation theory; Magnus 1985, "On differentiating eigenvalues and eigenvectors",
Econometric Theory 1(2)), and the eigenvector term Σⱼ vⱼ (vⱼᵀ dA vᵢ) / (λᵢ − λⱼ) with the gap
factor regularised, d / (d² + ε²) with ε = √eps · max|λ|: equal to 1/d to relative (ε/d)²
for distinct eigenvalues, bounded by 1/(2ε) as two of them meet. Differentiating the closed
form itself is not usable: the arccos of the cubic is infinitely steep at repeated
eigenvalues (every point of a regular grid), and LAPACK's rule divides by the gap.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._types import ArrayLike


def _gap_inverse(d: Array, scale: Array) -> Array:
    """1/d regularised below the gap ε = √eps · scale (0 where d = ε = 0)."""
    eps2 = jnp.finfo(d.dtype).eps * scale * scale
    den = d * d + eps2
    return jnp.where(den > 0, d / jnp.where(den > 0, den, 1.0), 0.0)


def _sym(da: Array) -> Array:
    return 0.5 * (da + jnp.swapaxes(da, -1, -2))


@jax.custom_jvp
def _safe_eigh(a: Array) -> tuple[Array, Array]:
    w, v = jnp.linalg.eigh(a)
    return w, v


@_safe_eigh.defjvp
def _safe_eigh_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    w, v = _safe_eigh(a)
    dp = jnp.swapaxes(v, -1, -2) @ _sym(da) @ v
    scale = jnp.max(jnp.abs(w), axis=-1)[..., None, None]
    # f[i, j] = 1 / (w_j − w_i) off the diagonal, regularised; 0 on it.
    f = _gap_inverse(w[..., None, :] - w[..., :, None], scale)
    f = f * (1.0 - jnp.eye(w.shape[-1], dtype=w.dtype))
    return (w, v), (jnp.diagonal(dp, axis1=-2, axis2=-1), v @ (f * dp))


@jax.jit
def safe_eigh(
    a: Float[ArrayLike, "*B n n"],
) -> tuple[Float[Array, "*B n"], Float[Array, "*B n n"]]:
    """`jnp.linalg.eigh` (ascending eigenvalues, eigenvectors as columns) with finite
    gradients at repeated eigenvalues (the gap factor regularised; module docstring)."""
    return _safe_eigh(jnp.asarray(a))


def _scaled_values(a: Array) -> tuple[Array, Array, Array]:
    """Ascending eigenvalues of a / trace, the scaled matrix and the trace scale."""
    # Scale by the trace so float32 neither under- nor overflows on tiny or huge clouds.
    tr = jnp.trace(a, axis1=-2, axis2=-1)
    s = jnp.where(tr > 0, tr, 1.0)
    a = a / s[:, None, None]
    q = jnp.trace(a, axis1=-2, axis2=-1) / 3.0
    p1 = a[:, 0, 1] ** 2 + a[:, 0, 2] ** 2 + a[:, 1, 2] ** 2
    p2 = (a[:, 0, 0] - q) ** 2 + (a[:, 1, 1] - q) ** 2 + (a[:, 2, 2] - q) ** 2 + 2.0 * p1
    p = jnp.sqrt(p2 / 6.0)
    safe_p = jnp.where(p > 0, p, 1.0)
    b = (a - q[:, None, None] * jnp.eye(3, dtype=a.dtype)) / safe_p[:, None, None]
    r = jnp.clip(jnp.linalg.det(b) / 2.0, -1.0, 1.0)
    phi = jnp.arccos(r) / 3.0
    hi = q + 2.0 * p * jnp.cos(phi)
    lo = q + 2.0 * p * jnp.cos(phi + 2.0 * jnp.pi / 3.0)
    mid = 3.0 * q - hi - lo
    lam = jnp.where(p[:, None] > 0, jnp.stack([lo, mid, hi], axis=1), q[:, None])
    return lam, a, s


def _smallest(a: Array) -> tuple[Array, Array]:
    lam, a, s = _scaled_values(a)
    lo = lam[:, 0]
    m = a - lo[:, None, None] * jnp.eye(3, dtype=a.dtype)
    crosses = jnp.stack(
        [jnp.cross(m[:, 0], m[:, 1]), jnp.cross(m[:, 0], m[:, 2]), jnp.cross(m[:, 1], m[:, 2])],
        axis=1,
    )
    norms = jnp.sum(crosses * crosses, axis=-1)
    best = jnp.argmax(norms, axis=1)
    v = jnp.take_along_axis(crosses, best[:, None, None], axis=1)[:, 0]
    vn = jnp.sqrt(jnp.take_along_axis(norms, best[:, None], axis=1))
    # λ0 repeated: A − λ0 I has rank ≤ 1, so any unit vector orthogonal to its largest row.
    row = jnp.take_along_axis(m, jnp.argmax(jnp.sum(m * m, -1), 1)[:, None, None], axis=1)[:, 0]
    alt = jnp.cross(row, jnp.eye(3, dtype=a.dtype)[jnp.argmin(jnp.abs(row), axis=1)])
    altn = jnp.linalg.norm(alt, axis=1, keepdims=True)
    z = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], a.dtype), v.shape)
    thresh = 1e-10
    vec = jnp.where(
        vn > thresh,
        v / jnp.where(vn > thresh, vn, 1.0),
        jnp.where(altn > thresh, alt / jnp.where(altn > thresh, altn, 1.0), z),
    )
    return lam * s[:, None], vec


def _complement(v: Array) -> Array:
    """Rows e1, e2 [B, 2, 3] of an orthonormal basis of the plane orthogonal to unit v."""
    axis = jnp.eye(3, dtype=v.dtype)[jnp.argmin(jnp.abs(v), axis=-1)]
    e1 = jnp.cross(v, axis)
    e1 = e1 / jnp.linalg.norm(e1, axis=-1, keepdims=True)
    return jnp.stack([e1, jnp.cross(v, e1)], axis=-2)


_smallest_jvp = jax.custom_jvp(_smallest)


def _perturbation(a: Array, da: Array) -> tuple[Array, Array, Array, Array]:
    """(λ, v0) of `_smallest` and their first-order changes along da (module docstring)."""
    # Through the custom rule again, so that derivatives of derivatives stay guarded.
    lam, v0 = _smallest_jvp(a)
    da = _sym(da)
    # The other two eigenvectors: the 2×2 eigenproblem of A on v0's orthogonal plane
    # (Jacobi rotation angle); any pair when λ1 = λ2, which the gap factor then ignores.
    e = _complement(v0)
    b = jnp.einsum("bri,bij,bsj->brs", e, a, e)
    theta = 0.5 * jnp.arctan2(2.0 * b[:, 0, 1], b[:, 0, 0] - b[:, 1, 1])
    c, s = jnp.cos(theta)[:, None], jnp.sin(theta)[:, None]
    v2 = c * e[:, 0] + s * e[:, 1]
    v1 = c * e[:, 1] - s * e[:, 0]
    quad = lambda x, y: jnp.einsum("bi,bij,bj->b", x, da, y)  # noqa: E731
    dlam = jnp.stack([quad(v0, v0), quad(v1, v1), quad(v2, v2)], axis=1)
    scale = jnp.max(jnp.abs(lam), axis=1)
    dv0 = (
        v1 * (quad(v1, v0) * _gap_inverse(lam[:, 0] - lam[:, 1], scale))[:, None]
        + v2 * (quad(v2, v0) * _gap_inverse(lam[:, 0] - lam[:, 2], scale))[:, None]
    )
    return lam, v0, dlam, dv0


@_smallest_jvp.defjvp
def _smallest_rule(primals, tangents):
    (a,), (da,) = primals, tangents
    lam, v0, dlam, dv0 = _perturbation(a, da)
    return (lam, v0), (dlam, dv0)


def _upper(a: Array) -> Array:
    """The six distinct entries (xx, yy, zz, xy, xz, yz) [B, 6] of symmetric [B, 3, 3]."""
    return jnp.stack(
        [a[:, 0, 0], a[:, 1, 1], a[:, 2, 2], a[:, 0, 1], a[:, 0, 2], a[:, 1, 2]], axis=1
    )


def _full(six: Array) -> Array:
    xx, yy, zz, xy, xz, yz = (six[:, i] for i in range(6))
    return jnp.stack(
        [jnp.stack(r, axis=1) for r in ((xx, xy, xz), (xy, yy, yz), (xz, yz, zz))], axis=1
    )


@jax.custom_jvp
def _values(six: Array) -> Array:
    # The solve of `_scaled_values` on six separate entries: the same arithmetic, but XLA's
    # CPU loops over [B] arrays run about 3× faster than over the entries of [B, 3, 3].
    tr = six[:, 0] + six[:, 1] + six[:, 2]
    s = jnp.where(tr > 0, tr, 1.0)
    xx, yy, zz, xy, xz, yz = (six[:, i] / s for i in range(6))
    q = (xx + yy + zz) / 3.0
    p = jnp.sqrt(
        ((xx - q) ** 2 + (yy - q) ** 2 + (zz - q) ** 2 + 2.0 * (xy**2 + xz**2 + yz**2)) / 6.0
    )
    safe_p = jnp.where(p > 0, p, 1.0)
    a, b, c = (xx - q) / safe_p, (yy - q) / safe_p, (zz - q) / safe_p
    d, e, f = xy / safe_p, xz / safe_p, yz / safe_p
    det = a * (b * c - f * f) - d * (d * c - f * e) + e * (d * f - b * e)
    phi = jnp.arccos(jnp.clip(det / 2.0, -1.0, 1.0)) / 3.0
    hi = q + 2.0 * p * jnp.cos(phi)
    lo = q + 2.0 * p * jnp.cos(phi + 2.0 * jnp.pi / 3.0)
    lam = jnp.where(p[:, None] > 0, jnp.stack([lo, 3.0 * q - hi - lo, hi], axis=1), q[:, None])
    return lam * s[:, None]


@_values.defjvp
def _values_rule(primals, tangents):
    (six,), (dsix,) = primals, tangents
    # The eigenvectors only where a derivative is asked for: the forward pass skips them.
    _, _, dlam, _ = _perturbation(_full(six), _full(dsix))
    return _values(six), dlam


@jax.jit
def eigh3_values(cov: Float[ArrayLike, "B 3 3"]) -> Float[Array, "B 3"]:
    """The ascending eigenvalues of `eigh3_smallest` alone (the same closed form, equal to
    rounding), without the eigenvector: the octree's coplanarity test needs σ only. Reads the
    upper triangle; the same guarded JVP (symmetric tangents)."""
    return _values(_upper(jnp.asarray(cov)))


@jax.jit
def eigh3_smallest(
    cov: Float[ArrayLike, "B 3 3"],
) -> tuple[Float[Array, "B 3"], Float[Array, "B 3"]]:
    """Ascending eigenvalues [B, 3] and the unit eigenvector of the smallest one [B, 3].

    Where λ0 is not simple (e.g. collinear or coincident points) the vector is one unit
    vector of its eigenspace; where A = 0 it is (0, 0, 1). Differentiable, with finite
    gradients at repeated eigenvalues (module docstring).
    """
    return _smallest_jvp(jnp.asarray(cov))
