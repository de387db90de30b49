"""Closed-form eigen-decomposition of batches of symmetric 3×3 matrices (Smith 1961,
"Eigenvalues of a symmetric 3×3 matrix", CACM 4(4)).

Eigenvalues from the trigonometric solution of the characteristic cubic; the eigenvector of
the smallest one as the longest cross product of two rows of A − λ0·I. Branch-free and
elementwise, so it vectorises where LAPACK's batched `eigh` loops (on the CPU here it is
about 50× faster for 32k matrices). It serves the PCA of neighbourhoods and octree cells,
where only λ and the normal are needed; `jnp.linalg.eigh` stays the reference in tests.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._types import ArrayLike


@jax.jit
def eigh3_smallest(
    cov: Float[ArrayLike, "B 3 3"],
) -> tuple[Float[Array, "B 3"], Float[Array, "B 3"]]:
    """Ascending eigenvalues [B, 3] and the unit eigenvector of the smallest one [B, 3].

    Where λ0 is not simple (e.g. collinear or coincident points) the vector is one unit
    vector of its eigenspace; where A = 0 it is (0, 0, 1).
    """
    a = jnp.asarray(cov)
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
