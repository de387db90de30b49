"""One round of the parallel point-pair contraction, compiled (numba).

As a dozen NumPy passes over the candidate edges (batched gathers, einsums, three ufunc.at
scatters) a round was 23 ms on the bunny's 170k edges and the ten rounds a quarter of the
simplify + reconstruct pipeline; one compiled loop over the edges computes the same costs and
the same matching in a few ms, with no [E, 10] temporaries at any size. `contract` imports
this module on first use.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def contraction_round(homog, q10, feature, radius, edge_i, edge_j, uniformity, feature_weight):
    """(selected [E] bool, survivor [E], cost [E], reach [E]) for candidate edges (edge_i,
    edge_j); q10 holds the upper triangles of the points' 4×4 quadrics (see `_contraction`)."""
    n, e = homog.shape[0], edge_i.size
    # vᵀ(Q_a + Q_b)v = o(v)·(q_a + q_b), o(v) the weighted upper triangle of vvᵀ.
    o = np.empty((n, 10))
    own = np.empty(n)
    for p in range(n):
        s, m = 0.0, 0
        for r in range(4):
            for c in range(r, 4):
                o[p, m] = homog[p, r] * homog[p, c] * (1.0 if r == c else 2.0)
                s += o[p, m] * q10[p, m]
                m += 1
        own[p] = s
    cost, reach, prio = np.empty(e), np.empty(e), np.empty(e)
    survivor = np.empty(e, edge_i.dtype)
    best = np.full(n, np.inf)
    for t in range(e):
        a, b = edge_i[t], edge_j[t]
        ci, cj = own[a], own[b]
        for m in range(10):
            ci += o[a, m] * q10[b, m]
            cj += o[b, m] * q10[a, m]
        fi, fj = feature[a], feature[b]
        # A feature point survives its pair; otherwise the cheaper position does.
        keep_a = fi > fj if abs(fi - fj) > 0.25 else ci <= cj
        dx, dy, dz = homog[a, 0] - homog[b, 0], homog[a, 1] - homog[b, 1], homog[a, 2] - homog[b, 2]
        gap = math.sqrt(dx * dx + dy * dy + dz * dz)
        if keep_a:
            r, c, survivor[t] = max(radius[a], gap + radius[b]), ci, a
        else:
            r, c, survivor[t] = max(radius[b], gap + radius[a]), cj, b
        c = max(c, 0.0) + uniformity * r * r
        cost[t], reach[t] = c, r
        prio[t] = c * (1.0 + feature_weight * max(fi, fj))
        best[a] = min(best[a], prio[t])
        best[b] = min(best[b], prio[t])
    # A matching: each selected edge is the cheapest of both its points (ties: lowest edge).
    first = np.full(n, e)
    for t in range(e):
        a, b = edge_i[t], edge_j[t]
        if prio[t] == best[a] and prio[t] == best[b]:
            first[a] = min(first[a], t)
            first[b] = min(first[b], t)
    selected = np.zeros(e, np.bool_)
    for t in range(e):
        selected[t] = first[edge_i[t]] == t and first[edge_j[t]] == t
    return selected, survivor, cost, reach
