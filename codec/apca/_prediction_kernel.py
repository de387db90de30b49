"""Breadth-first mesh levels and the spatial predictor's reconstruction, compiled (numba).

The decoder of entropy codecs 2 and 3 needs the levels of the face graph (spec §6.4) and then
rebuilds each basis row level by level. With SciPy's graph routines and one sparse product per
level and row, that took longer than the entropy stage (pdance: ~80 levels × 3 axes); these
loops visit each vertex and parent once. `_prediction` imports this module on first use.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def neighbours(faces, v):
    """The undirected edge graph of faces int64 [T, 3] as CSR (start [V + 1], index), each
    vertex's neighbours sorted and unique (a repeated corner gives a self-loop, as a sparse
    adjacency would)."""
    deg = np.zeros(v + 1, np.int64)
    for t in range(faces.shape[0]):
        for c in range(3):
            deg[faces[t, c] + 1] += 2
    for i in range(v):
        deg[i + 1] += deg[i]
    fill = deg[:-1].copy()
    raw = np.empty(deg[v], np.int32)  # vertices < 2^26 (HEAD); half the fresh pages of int64
    for t in range(faces.shape[0]):
        for c in range(3):
            a, b = faces[t, c], faces[t, (c + 1) % 3]
            raw[fill[a]] = b
            fill[a] += 1
            raw[fill[b]] = a
            fill[b] += 1
    start = np.zeros(v + 1, np.int64)
    index = np.empty(deg[v], np.int64)
    n = 0
    for i in range(v):
        row = raw[deg[i] : deg[i + 1]]
        for j in range(1, row.size):  # insertion sort: rows are short (~12)
            x = row[j]
            m = j - 1
            while m >= 0 and row[m] > x:
                row[m + 1] = row[m]
                m -= 1
            row[m + 1] = x
        for j in range(row.size):
            if j == 0 or row[j] != row[j - 1]:
                index[n] = row[j]
                n += 1
        start[i + 1] = n
    return start, index[:n]


@numba.njit(cache=True, nogil=True)
def levels(start, index, v):
    """(order, bounds, ptr, parents): the BFS level of each vertex from the lowest index of its
    component, vertices sorted by (level, index) into `order`, level ℓ = order[bounds[ℓ]:
    bounds[ℓ + 1]]; the parents (neighbours one level up) of order[i] are parents[ptr[i]:
    ptr[i + 1]] (none at level 0)."""
    level = np.full(v, -1, np.int64)
    queue = np.empty(v, np.int64)
    for seed in range(v):
        if level[seed] >= 0:
            continue
        level[seed] = 0
        head, tail = 0, 1
        queue[0] = seed
        while head < tail:
            u = queue[head]
            head += 1
            for j in range(start[u], start[u + 1]):
                x = index[j]
                if level[x] < 0:
                    level[x] = level[u] + 1
                    queue[tail] = x
                    tail += 1
    n_levels = 0
    for i in range(v):
        n_levels = max(n_levels, level[i] + 1)
    bounds = np.zeros(n_levels + 1, np.int64)
    for i in range(v):
        bounds[level[i] + 1] += 1
    for ell in range(n_levels):
        bounds[ell + 1] += bounds[ell]
    fill = bounds[:-1].copy()
    order = np.empty(v, np.int64)
    for i in range(v):  # ascending index within each level
        order[fill[level[i]]] = i
        fill[level[i]] += 1
    ptr = np.zeros(v + 1, np.int64)
    for t in range(v):
        u = order[t]
        n = 0
        for j in range(start[u], start[u + 1]):
            if level[index[j]] == level[u] - 1:
                n += 1
        ptr[t + 1] = ptr[t] + n
    parents = np.empty(ptr[v], np.int64)
    for t in range(v):
        u = order[t]
        n = ptr[t]
        for j in range(start[u], start[u + 1]):
            if level[index[j]] == level[u] - 1:
                parents[n] = index[j]
                n += 1
    return order, bounds, ptr, parents


@numba.njit(cache=True, nogil=True, inline="always")
def _floor_div(a, d, df):
    """⌊a / d⌋ for d > 0. Through binary64 when |a| < 2^52: the quotient is then rounded by
    less than 1/d, so its floor is exact (a 64-bit integer division costs several times more)."""
    if -(1 << 52) < a < (1 << 52):
        return np.int64(np.floor(float(a) / df))
    return a // d


@numba.njit(cache=True, nogil=True, inline="always")
def _bit_length(d):
    e = 0
    while d >> e:
        e += 1
    return e


@numba.njit(cache=True, nogil=True)
def reconstruct_rows(rows, order, bounds, ptr, parents, w):
    """Inverse of the spatial residual (spec §6.4) of k fields, row i with extrapolation
    weight w[i] in quarters (floor divisions): residual rows int64 [k, V] in level order →
    fields [k, V] by vertex (`reconstruct_levels` on a copy)."""
    k, v = rows.shape
    q = np.empty((v, k), np.int64)
    for c in range(k):
        for t in range(v):
            q[t, c] = rows[c, t]
    out = np.empty((k, v), np.int64)
    reconstruct_levels(q, order, bounds, ptr, parents, w, np.empty((v, k), np.int64), out)
    return out


@numba.njit(cache=True, nogil=True)
def reconstruct_levels(q, order, bounds, ptr, parents, w, pi1, out):
    """`reconstruct_rows` in place: q int64 [V, k], residuals by level position, becomes the
    fields by level position, and out [k, V] receives them by vertex. Works on level positions
    so that a vertex's parents' values are contiguous. pi1 [V, k] is scratch for the parents'
    first predictions, needed only where some w[i] > 0 (else any [0, k] array)."""
    v, k = q.shape
    at = np.empty(v, np.int64)
    for t in range(v):
        at[order[t]] = t
    extrapolate = False
    for c in range(k):
        extrapolate |= w[c] != 0
    b1 = bounds[1] if bounds.size > 1 else 0
    if extrapolate:
        pi1[:b1] = q[:b1]
    s1 = np.empty(k, np.int64)
    s2 = np.zeros(k, np.int64)
    for t in range(b1, v):
        n = ptr[t + 1] - ptr[t]
        s1[:] = 0
        for j in range(ptr[t], ptr[t + 1]):
            p = at[parents[j]]
            for c in range(k):
                s1[c] += q[p, c]
        if extrapolate:
            s2[:] = 0
            for j in range(ptr[t], ptr[t + 1]):
                p = at[parents[j]]
                for c in range(k):
                    s2[c] += pi1[p, c]
        d = 2 * n
        if d & (d - 1) == 0:
            # 1, 2, 4 parents (most vertices): ⌊a / d⌋ is an arithmetic shift, for every a
            e = _bit_length(d) - 1
            for c in range(k):
                p1 = (2 * s1[c] + n) >> e
                pred = p1
                if extrapolate:
                    pi1[t, c] = p1
                    if w[c]:
                        p2 = (2 * s2[c] + n) >> e
                        pred = p1 + ((w[c] * (p1 - p2) + 2) >> 2)  # arithmetic shift: ⌊x / 4⌋
                q[t, c] += pred
            continue
        df = float(d)
        for c in range(k):
            p1 = _floor_div(2 * s1[c] + n, d, df)
            pred = p1
            if extrapolate:
                pi1[t, c] = p1
                if w[c]:
                    p2 = _floor_div(2 * s2[c] + n, d, df)
                    pred = p1 + ((w[c] * (p1 - p2) + 2) >> 2)  # arithmetic shift: ⌊x / 4⌋
            q[t, c] += pred
    for t in range(v):
        u = order[t]
        for c in range(k):
            out[c, u] = q[t, c]


@numba.njit(cache=True, nogil=True)
def residual_sums(rows, order, bounds, ptr, parents, n_w):
    """Σ_v |r(v)| of each field of rows int64 [k, V] (by vertex) under the spatial predictor of
    spec §6.4 with each weight w = 0..n_w − 1 quarters: int64 [n_w, k] (the encoder's choice of
    a row's weight, without the [V, k] residuals of every weight)."""
    k, v = rows.shape
    at = np.empty(v, np.int64)
    for t in range(v):
        at[order[t]] = t
    q = np.empty((v, k), np.int64)
    pi1 = np.empty((v, k), np.int64)
    for c in range(k):
        for t in range(v):
            q[t, c] = rows[c, order[t]]
    out = np.zeros((n_w, k), np.int64)
    b1 = bounds[1] if bounds.size > 1 else 0
    for t in range(b1):
        for c in range(k):
            pi1[t, c] = q[t, c]
            for w in range(n_w):
                out[w, c] += abs(q[t, c])
    s1 = np.empty(k, np.int64)
    s2 = np.empty(k, np.int64)
    for t in range(b1, v):
        n = ptr[t + 1] - ptr[t]
        s1[:] = 0
        s2[:] = 0
        for j in range(ptr[t], ptr[t + 1]):
            p = at[parents[j]]
            for c in range(k):
                s1[c] += q[p, c]
                s2[c] += pi1[p, c]
        d = 2 * n
        df = float(d)
        for c in range(k):
            p1 = _floor_div(2 * s1[c] + n, d, df)
            p2 = _floor_div(2 * s2[c] + n, d, df)
            pi1[t, c] = p1
            for w in range(n_w):
                out[w, c] += abs(q[t, c] - p1 - ((w * (p1 - p2) + 2) >> 2))
    return out


@numba.njit(cache=True, nogil=True)
def float_residual(x, w4, order, bounds, ptr, parents):
    """R x: the spatial predictor's residuals (spec §6.4) in real arithmetic, of the fields
    x float64 [V, k] by vertex, column c extrapolated by w4[c] = w/4: x − π1 − w4 (π1 − π2),
    0 on the seeds. Returns r [V, k] by vertex."""
    v, k = x.shape
    pi1 = np.empty((v, k))
    r = np.zeros((v, k))
    b1 = bounds[1] if bounds.size > 1 else 0
    for t in range(b1):
        u = order[t]
        for c in range(k):
            pi1[u, c] = x[u, c]
    for t in range(b1, v):
        u = order[t]
        inv = 1.0 / (ptr[t + 1] - ptr[t])
        for c in range(k):
            pi1[u, c] = 0.0
        for j in range(ptr[t], ptr[t + 1]):
            p = parents[j]
            for c in range(k):
                pi1[u, c] += x[p, c]
        for c in range(k):
            pi1[u, c] *= inv
    s = np.empty(k)
    for t in range(b1, v):
        u = order[t]
        inv = 1.0 / (ptr[t + 1] - ptr[t])
        for c in range(k):
            s[c] = 0.0
        for j in range(ptr[t], ptr[t + 1]):
            p = parents[j]
            for c in range(k):
                s[c] += pi1[p, c]
        for c in range(k):
            r[u, c] = x[u, c] - pi1[u, c] - w4[c] * (pi1[u, c] - s[c] * inv)
    return r


@numba.njit(cache=True, nogil=True)
def float_normal(x, weight, w4, order, bounds, ptr, parents):
    """x + Rᵀ (weight ∘ R x) for `float_residual`'s R (the normal operator of a weighted
    least-squares refit), fields float64 [V, k] by vertex."""
    v, k = x.shape
    r = float_residual(x, w4, order, bounds, ptr, parents)
    out = x.copy()
    gp = np.zeros((v, k))  # the gradient with respect to π1
    g = np.empty(k)
    b1 = bounds[1] if bounds.size > 1 else 0
    for t in range(b1, v):
        u = order[t]
        inv = 1.0 / (ptr[t + 1] - ptr[t])
        for c in range(k):
            gc = weight[u, c] * r[u, c]
            out[u, c] += gc
            gp[u, c] -= (1.0 + w4[c]) * gc
            g[c] = w4[c] * gc * inv
        for j in range(ptr[t], ptr[t + 1]):
            p = parents[j]
            for c in range(k):
                gp[p, c] += g[c]
    for t in range(b1):
        u = order[t]
        for c in range(k):
            out[u, c] += gp[u, c]
    for t in range(b1, v):
        u = order[t]
        inv = 1.0 / (ptr[t + 1] - ptr[t])
        for j in range(ptr[t], ptr[t + 1]):
            p = parents[j]
            for c in range(k):
                out[p, c] += gp[u, c] * inv
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _predict(s1, s2, n, w, df):
    """Spec §6.4's prediction of one field from its n parents' summed codes s1 and summed first
    predictions s2, weight w quarters: (π1, prediction). df = float(2n)."""
    d = 2 * n
    p1 = _floor_div(2 * s1 + n, d, df)
    if not w:
        return p1, p1
    p2 = _floor_div(2 * s2 + n, d, df)
    return p1, p1 + ((w * (p1 - p2) + 2) >> 2)  # arithmetic shift: ⌊x / 4⌋


@numba.njit(cache=True, nogil=True)
def deadzone_rows(t, order, bounds, ptr, parents, w, theta):
    """The encoder's closed-loop quantisation of the real fields t float64 [k, V] (by vertex)
    under the spatial predictor of spec §6.4, row c with weight w[c] quarters: seeds rint(t),
    every other vertex, level by level, its prediction from the codes already chosen plus the
    residual rounded with a dead zone theta. Returns (codes, |residuals|), float64 [V, k] by
    vertex (the seeds' |residual| is their |code|)."""
    k, v = t.shape
    q = np.zeros((v, k), np.int64)
    pi1 = np.zeros((v, k), np.int64)
    mag = np.zeros((v, k))
    b1 = bounds[1] if bounds.size > 1 else 0
    for i in range(b1):
        u = order[i]
        for c in range(k):
            q[u, c] = np.int64(np.rint(t[c, u]))
            pi1[u, c] = q[u, c]
            mag[u, c] = abs(q[u, c])
    s1 = np.empty(k, np.int64)
    s2 = np.empty(k, np.int64)
    for i in range(b1, v):
        u = order[i]
        n = ptr[i + 1] - ptr[i]
        s1[:] = 0
        s2[:] = 0
        for j in range(ptr[i], ptr[i + 1]):
            p = parents[j]
            for c in range(k):
                s1[c] += q[p, c]
                s2[c] += pi1[p, c]
        df = float(2 * n)
        for c in range(k):
            pi1[u, c], pred = _predict(s1[c], s2[c], n, w[c], df)
            d = t[c, u] - pred
            m = max(np.floor(abs(d) + (0.5 - theta)), 0.0)
            q[u, c] = pred + np.int64(m) if d >= 0 else pred - np.int64(m)
            mag[u, c] = m
    return q.astype(np.float64), mag


@numba.njit(cache=True, nogil=True)
def rdoq_rows(t, mag, act, down1, down, edges, order, bounds, ptr, parents, w):
    """`_search._rdoq_rows`' closed loop over the levels: the real fields t float64 [k, V] (by
    vertex), row c with weight w[c] quarters; each residual d takes the magnitude ⌊|d| + ½⌋ or
    one less where 2(|d| − m) + 1 < (down1 if m = 1 else down)[class, c], the class counting
    the `edges` ≤ act + 2 · (the largest |residual| of this pass among the parents); seeds
    rint(t), with |residuals| mag [V, k]. Returns the codes float64 [V, k] by vertex."""
    k, v = t.shape
    out = np.zeros((v, k), np.int64)
    pi1 = np.zeros((v, k), np.int64)
    coded = np.zeros((v, k))
    b1 = bounds[1] if bounds.size > 1 else 0
    for i in range(b1):
        u = order[i]
        for c in range(k):
            out[u, c] = np.int64(np.rint(t[c, u]))
            pi1[u, c] = out[u, c]
            coded[u, c] = mag[u, c]
    s1 = np.empty(k, np.int64)
    s2 = np.empty(k, np.int64)
    top = np.empty(k)
    for i in range(b1, v):
        u = order[i]
        n = ptr[i + 1] - ptr[i]
        s1[:] = 0
        s2[:] = 0
        top[:] = 0.0
        for j in range(ptr[i], ptr[i + 1]):
            p = parents[j]
            for c in range(k):
                s1[c] += out[p, c]
                s2[c] += pi1[p, c]
                top[c] = max(top[c], coded[p, c])
        df = float(2 * n)
        for c in range(k):
            pi1[u, c], pred = _predict(s1[c], s2[c], n, w[c], df)
            val = act[u, c] + 2.0 * top[c]
            cls = 0
            for e in range(edges.size):
                if edges[e] <= val:
                    cls += 1
            d = t[c, u] - pred
            a = abs(d)
            m = np.floor(a + 0.5)
            if m >= 1.0:
                limit = down1[cls, c] if m == 1.0 else down[cls, c]
                if 2.0 * (a - m) + 1.0 < limit:
                    m -= 1.0
            out[u, c] = pred + np.int64(m) if d >= 0 else pred - np.int64(m)
            coded[u, c] = m
    return out.astype(np.float64)
