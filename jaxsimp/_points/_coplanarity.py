"""The octree's per-cell coplanarity test as one jitted JAX kernel (thesis §4.1.2; surface
variation of Pauly, Gross and Kobbelt 2002, "Efficient simplification of point-sampled
surfaces", IEEE Visualization).

The points arrive sorted by cell, as `_octree`'s Morton order lays out every cell of every
level as a run of points. Segment sums over those runs give each cell's centroid and
covariance, computed in the cell's own frame (coordinates in cell widths at its level, so a
deep cell loses no precision to its position in the root cube); the closed-form eigenvalues
(`eigh3_values`, guarded JVP) give σ = λ0 / (λ0 + λ1 + λ2); a segment minimum gives the
*relevant point*, the point nearest the centroid (fig. 4.5b). Shapes are static: the caller
pads points and cells to a few bucket sizes (`_padding.bucket`) and passes the level as an
array, so one compile serves every level of every cloud of that size.

σ is differentiable in the points (segment sums are linear; the eigenvalue derivative is
vᵀ dA v), with finite gradients on regular grids and duplicate points, like the other PCA
kernels. The octree's host loop (which cells to visit and split next) stays in `_octree`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from .._types import ArrayLike
from ._eigh3 import eigh3_values
from ._normals import surface_variation

# Two points this close (relative) to a cell's centroid are a tie, resolved by the lower index.
_TIE = 1e-9
_PAIRS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # xx, yy, zz, xy, xz, yz
_FULL = ((0, 3, 4), (3, 1, 5), (4, 5, 2))  # the 3×3 matrix from those six


@functools.partial(jax.jit, static_argnames=("num_cells",))
def cell_variation(
    points: Float[ArrayLike, "N 3"],
    cells: Int[ArrayLike, N],
    index: Int[ArrayLike, N],
    *,
    level: Int[ArrayLike, ""] | int = 0,
    num_cells: int,
) -> tuple[Float[Array, C], Int[Array, C]]:
    """Surface variation σ and relevant point of every cell of one octree level.

    Args:
        points: [N, 3] positions in the root cube's unit coordinates [0, 1)³, sorted by cell.
        cells: [N] int, the cell of each point, non-decreasing, in [0, num_cells); padding
            rows go to a cell of their own, e.g. the last.
        index: [N] int, each point's identity (e.g. its input index): the relevant point is
            reported by it, and ties (within 1e-9 relative) go to the smallest.
        level: the octree level L of these cells, 0…21 (a cell is 2^-L wide), e.g. 5.
        num_cells: C, a static size ≥ the number of cells (one compile per C and N).

    Returns:
        (σ [C] in [0, 1/3], in the points' dtype, 0 for cells of fewer than two distinct
        points and for empty cells; relevant [C], the `index` of the point nearest each
        cell's centroid, the dtype's maximum for empty cells).
    """
    x = jnp.asarray(points)
    cells, index = jnp.asarray(cells), jnp.asarray(index)
    side = jnp.left_shift(1, jnp.asarray(level, jnp.int32))
    scaled = x * side.astype(x.dtype)
    # Each point in its cell's frame: the same numbers as the NumPy path, exactly.
    local = scaled - jnp.minimum(jnp.floor(scaled), (side - 1).astype(x.dtype))
    segment = functools.partial(
        jax.ops.segment_sum, segment_ids=cells, num_segments=num_cells, indices_are_sorted=True
    )
    count = segment(jnp.ones(cells.shape, x.dtype))
    safe = jnp.maximum(count, 1.0)[:, None]
    centred = local - (segment(local) / safe)[cells]
    prods = jnp.stack([centred[:, i] * centred[:, j] for i, j in _PAIRS], axis=1)
    cov = (segment(prods) / safe)[:, jnp.asarray(_FULL)]
    sigma = surface_variation(eigh3_values(cov))
    d2 = jax.lax.stop_gradient(jnp.sum(prods[:, :3], axis=1))
    least = jax.ops.segment_min(d2, cells, num_segments=num_cells, indices_are_sorted=True)
    nearest = d2 <= least[cells] * (1.0 + _TIE)
    relevant = jax.ops.segment_min(
        jnp.where(nearest, index, jnp.iinfo(index.dtype).max),
        cells,
        num_segments=num_cells,
        indices_are_sorted=True,
    )
    return sigma, relevant
