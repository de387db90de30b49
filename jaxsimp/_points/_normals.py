"""Normals and surface variation from neighbourhood PCA (thesis §3.2; Pauly et al. 2002), and
consistent orientation by minimum-spanning-tree propagation (Hoppe et al. 1992).

For every point the covariance of its neighbourhood (the point and its k nearest neighbours)
is decomposed with a batched 3×3 `eigh`: the normal is the eigenvector of the smallest
eigenvalue λ0, and the surface variation is σ = λ0 / (λ0 + λ1 + λ2) ∈ [0, 1/3] (0 on a plane).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from .._padding import bucket, map_rows, pad_rows
from .._types import ArrayLike, Points
from ._eigh3 import eigh3_smallest, safe_eigh
from ._neighbours import knn

_ORIENT_K = 6


def _covariances(x: Array, neighbours: Array, at: Array | None = None) -> Array:
    own = x if at is None else x[at]
    nb = neighbours if at is None else neighbours[at]
    hood = jnp.concatenate([own[:, None, :], x[nb]], axis=1)
    centred = hood - hood.mean(axis=1, keepdims=True)
    return jnp.einsum("nki,nkj->nij", centred, centred) / hood.shape[1]


@jax.jit
def covariance_eigh(
    points: Float[ArrayLike, "N 3"], neighbours: Int[ArrayLike, "N k"]
) -> tuple[Float[Array, "N 3"], Float[Array, "N 3 3"]]:
    """Eigenvalues (ascending) and eigenvectors (columns) of each neighbourhood's covariance.

    The neighbourhood of point i is i itself and `points[neighbours[i]]`; batched `eigh` with
    finite gradients at repeated eigenvalues (`_eigh3.safe_eigh`).
    """
    return safe_eigh(_covariances(jnp.asarray(points), jnp.asarray(neighbours)))


def surface_variation(eigenvalues: Float[ArrayLike, "*B 3"]) -> Float[Array, "*B"]:
    """σ = λ0 / (λ0 + λ1 + λ2) from ascending eigenvalues; 0 where all three are 0."""
    lam = jnp.clip(jnp.asarray(eigenvalues), 0.0, None)
    total = lam.sum(axis=-1)
    return jnp.where(total > 0, lam[..., 0] / jnp.where(total > 0, total, 1.0), 0.0)


@jax.jit
def pca_normals(
    points: Float[ArrayLike, "N 3"],
    neighbours: Int[ArrayLike, "N k"],
    at: Int[ArrayLike, M] | None = None,
) -> tuple[Float[Array, "M 3"], Float[Array, M]]:
    """Unoriented unit normals and surface variation σ of every point, or of the points
    `at` (closed-form eigh)."""
    lam, vec = eigh3_smallest(_covariances(jnp.asarray(points), jnp.asarray(neighbours), at))
    return vec, surface_variation(lam)


def orient_normals(
    points: Points, normals: Float[ArrayLike, "N 3"], neighbours: Int[ArrayLike, "N k"]
) -> Float[np.ndarray, N]:
    """Signs (±1 per point) that make `normals` consistent, by MST propagation (Hoppe 1992).

    Edge weight 1 − |n_i · n_j| over the symmetrised graph of the first 6 neighbours, so that
    propagation follows nearly parallel normals first. Each connected component is rooted at
    its highest point (max z), whose normal is made to point up (+z), as in Hoppe et al.; every
    other point takes its tree parent's sign, flipped where their normals disagree (Prim's
    algorithm, compiled: `_orient_kernel`).
    """
    # Imported on first use: `import jaxsimp` does not pay numba's import.
    from ._orient_kernel import mst_signs

    height = np.asarray(points)[:, 2].astype(np.float64)
    nrm = np.ascontiguousarray(normals, dtype=np.float64)
    # The nearest few neighbours make a connected enough graph; more only slow the tree.
    nb = np.ascontiguousarray(np.asarray(neighbours)[:, :_ORIENT_K], dtype=np.int32)
    return mst_signs(nrm, height, nb).astype(np.float64)


def estimate_normals(
    points: Points, *, k: int = 16, orient: bool = True
) -> tuple[Float[np.ndarray, "N 3"], Float[np.ndarray, N], Int[np.ndarray, "N k"]]:
    """Unit normals (consistently oriented unless `orient=False`), surface variation σ and the
    kNN indices used.

    Args:
        points: [N, 3] positions, N > k.
        k: neighbourhood size ≥ 3, e.g. 16.

    Normals and σ follow the input's dtype: float64 input gives float64 results, computed in
    float64 when JAX's x64 is enabled (else in float32, as JAX computes); other input float32.
    """
    if k < 3:
        raise ValueError(f"k must be ≥ 3 for a plane fit, got {k}")
    x = np.asarray(points)
    dtype = np.float64 if x.dtype == np.float64 else np.float32
    x = x.astype(dtype, copy=False)
    nb, _ = knn(x, k=k, distances=False)
    n = x.shape[0]
    size = bucket(n)
    xp, nbp = pad_rows(x, size), pad_rows(nb, size)
    nrm, sigma = map_rows(lambda at: pca_normals(xp, nbp, at), np.arange(n))
    nrm = nrm.astype(np.float64)
    if orient:
        nrm = nrm * orient_normals(x, nrm, nb)[:, None]
    return nrm.astype(dtype), np.asarray(sigma, dtype=dtype), nb
