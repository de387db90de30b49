"""One round of the parallel point-pair contraction, compiled (numba).

As a dozen NumPy passes over the candidate edges (batched gathers, einsums, three ufunc.at
scatters) a round was 23 ms on the bunny's 170k edges and the ten rounds a quarter of the
simplify + reconstruct pipeline; one compiled loop over the edges computes the same costs and
the same matching in a few ms, with no [E, 10] temporaries at any size (and, since the
2-million-point scaling run, no [N, 10] one and a single float per edge). `contract` imports
this module on first use.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# Row, column and weight of the 10 upper-triangle entries, in the order of `_contraction._UPPER`
# (an off-diagonal entry stands for its mirror too).
_ROW, _COL = np.triu_indices(4)
_TWICE = np.where(_ROW == _COL, 1.0, 2.0)


@numba.njit(cache=True, nogil=True, inline="always")
def _cross(homog, q10, p, other):
    """vᵀQ_other v for v = point p: o(v)·q_other, o(v) the weighted upper triangle of vvᵀ."""
    s = 0.0
    for m in range(10):
        s += homog[p, _ROW[m]] * homog[p, _COL[m]] * _TWICE[m] * q10[other, m]
    return s


@numba.njit(cache=True, nogil=True, inline="always")
def _pair(homog, q10, own, feature, radius, a, b, uniformity):
    """(survivor, cost, reach) of contracting the pair (a, b)."""
    ci = own[a] + _cross(homog, q10, a, b)
    cj = own[b] + _cross(homog, q10, b, a)
    fi, fj = feature[a], feature[b]
    # A feature point survives its pair; otherwise the cheaper position does.
    keep_a = fi > fj if abs(fi - fj) > 0.25 else ci <= cj
    dx, dy, dz = homog[a, 0] - homog[b, 0], homog[a, 1] - homog[b, 1], homog[a, 2] - homog[b, 2]
    gap = math.sqrt(dx * dx + dy * dy + dz * dz)
    if keep_a:
        r, c, v = max(radius[a], gap + radius[b]), ci, a
    else:
        r, c, v = max(radius[b], gap + radius[a]), cj, b
    return v, max(c, 0.0) + uniformity * r * r, r


@numba.njit(cache=True, nogil=True)
def contraction_round(homog, q10, feature, radius, edge_i, edge_j, uniformity, feature_weight):
    """(edges, survivor, cost, reach) of the pairs a round contracts, a matching of the
    candidate edges (edge_i, edge_j); q10 holds the upper triangles of the points' 4×4
    quadrics (see `_contraction`). Only the chosen pairs' costs are returned: one float per
    edge (the priority) is the round's only edge-sized array besides its inputs."""
    n, e = homog.shape[0], edge_i.size
    own = np.empty(n)
    for p in range(n):
        own[p] = _cross(homog, q10, p, p)
    prio = np.empty(e)
    best = np.full(n, np.inf)
    for t in range(e):
        a, b = edge_i[t], edge_j[t]
        _, c, _ = _pair(homog, q10, own, feature, radius, a, b, uniformity)
        prio[t] = c * (1.0 + feature_weight * max(feature[a], feature[b]))
        best[a] = min(best[a], prio[t])
        best[b] = min(best[b], prio[t])
    # A matching: each selected edge is the cheapest of both its points (ties: lowest edge).
    first = np.full(n, e)
    for t in range(e):
        a, b = edge_i[t], edge_j[t]
        if prio[t] == best[a] and prio[t] == best[b]:
            first[a] = min(first[a], t)
            first[b] = min(first[b], t)
    count = 0
    for t in range(e):
        if first[edge_i[t]] == t and first[edge_j[t]] == t:
            count += 1
    edges = np.empty(count, np.int64)
    survivor = np.empty(count, edge_i.dtype)
    cost, reach = np.empty(count), np.empty(count)
    count = 0
    for t in range(e):
        a, b = edge_i[t], edge_j[t]
        if first[a] == t and first[b] == t:
            edges[count] = t
            survivor[count], cost[count], reach[count] = _pair(
                homog, q10, own, feature, radius, a, b, uniformity
            )
            count += 1
    return edges, survivor, cost, reach
