"""Error-driven edge flips of a triangle mesh over a point cloud, compiled (numba).

`flip_gains` measures, for every interior edge, how much the squared distance of the input
points near it (the Voronoi regions of the edge's two vertices) to the two faces drops when
the edge is flipped, edges in parallel (bunny 10 %, 2 cores: 33 ms a pass against 92 ms on
one); `apply_flips` flips the best edges, each face at most once a pass. `_flip` imports this
module on first use, so `import jaxsimp` does not pay numba's import.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _closest_sq(px, py, pz, a, b, c):
    """Squared distance from p to triangle (a, b, c) (Ericson, Real-Time Collision Detection
    5.1.5; the same regions as `_metro.closest_points_on_triangles`)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0 and d2 <= 0:
        qx, qy, qz = a[0], a[1], a[2]
    else:
        bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc, vb, va = d1 * d4 - d3 * d2, d5 * d2 - d1 * d6, d3 * d6 - d5 * d4
        if d3 >= 0 and d4 <= d3:
            qx, qy, qz = b[0], b[1], b[2]
        elif d6 >= 0 and d5 <= d6:
            qx, qy, qz = c[0], c[1], c[2]
        elif vc <= 0 and d1 >= 0 and d3 <= 0:
            t = d1 / (d1 - d3) if d1 != d3 else 0.0
            qx, qy, qz = a[0] + t * abx, a[1] + t * aby, a[2] + t * abz
        elif vb <= 0 and d2 >= 0 and d6 <= 0:
            t = d2 / (d2 - d6) if d2 != d6 else 0.0
            qx, qy, qz = a[0] + t * acx, a[1] + t * acy, a[2] + t * acz
        elif va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
            den = (d4 - d3) + (d5 - d6)
            t = (d4 - d3) / den if den != 0 else 0.0
            qx, qy, qz = (
                b[0] + t * (c[0] - b[0]),
                b[1] + t * (c[1] - b[1]),
                b[2] + t * (c[2] - b[2]),
            )
        else:
            den = va + vb + vc
            v = vb / den if den != 0 else 0.0
            w = vc / den if den != 0 else 0.0
            qx, qy, qz = (
                a[0] + abx * v + acx * w,
                a[1] + aby * v + acy * w,
                a[2] + abz * v + acz * w,
            )
    return (px - qx) ** 2 + (py - qy) ** 2 + (pz - qz) ** 2


@numba.njit(cache=True, nogil=True, parallel=True)
def flip_gains(v, quads, x, start, members):
    """Squared-distance drop per interior edge quads[e] = (a, b, c, d) (faces (a, b, c) and
    (b, a, d) → (c, a, d) and (d, b, c)) over the points of the regions of a and b
    (members[start[u]:start[u + 1]] for vertex u): the points along the diagonal, where the
    two triangulations differ most (with c's and d's regions too: the same RMS within 1 %,
    at twice the time)."""
    out = np.zeros(quads.shape[0])
    for e in numba.prange(quads.shape[0]):
        a, b, c, d = v[quads[e, 0]], v[quads[e, 1]], v[quads[e, 2]], v[quads[e, 3]]
        gain = 0.0
        for k in range(2):
            u = quads[e, k]
            for s in range(start[u], start[u + 1]):
                j = members[s]
                px, py, pz = x[j, 0], x[j, 1], x[j, 2]
                old = min(_closest_sq(px, py, pz, a, b, c), _closest_sq(px, py, pz, b, a, d))
                new = min(_closest_sq(px, py, pz, c, a, d), _closest_sq(px, py, pz, d, b, c))
                gain += old - new
        out[e] = gain
    return out


@numba.njit(cache=True, nogil=True)
def apply_flips(v, faces, quads, face_pair, gains, order, edge_keys, min_cos):
    """Flip the edges in `order` (best gain first, gain > 0) whose two faces are untouched in
    this pass, whose new diagonal is not an edge yet (`edge_keys`: sorted keys lo·M + hi of the
    mesh's edges) and whose new faces keep within `min_cos` of the old faces' normals.
    Rewrites `faces` in place; returns which faces were rewritten."""
    m = v.shape[0]
    touched = np.zeros(faces.shape[0], np.bool_)
    # The diagonals added in this pass, per vertex (a vertex takes part in few flips a pass).
    added = np.full((m, _ADDED), -1, np.int64)
    count = np.zeros(m, np.int64)
    for e in order:
        if gains[e] <= 0:
            break
        f1, f2 = face_pair[e, 0], face_pair[e, 1]
        if touched[f1] or touched[f2]:
            continue
        a, b, c, d = quads[e, 0], quads[e, 1], quads[e, 2], quads[e, 3]
        if c == d:
            continue
        key = min(c, d) * m + max(c, d)
        at = np.searchsorted(edge_keys, key)
        if (
            (at < edge_keys.size and edge_keys[at] == key)
            or count[c] == _ADDED
            or count[d] == _ADDED
        ):
            continue
        if d in added[c, : count[c]]:
            continue
        n_old = _normal(v[a], v[b], v[c]) + _normal(v[b], v[a], v[d])
        n1, n2 = _normal(v[c], v[a], v[d]), _normal(v[d], v[b], v[c])
        if not (_cos(n1, n_old) > min_cos and _cos(n2, n_old) > min_cos):
            continue
        faces[f1, 0], faces[f1, 1], faces[f1, 2] = c, a, d
        faces[f2, 0], faces[f2, 1], faces[f2, 2] = d, b, c
        touched[f1] = touched[f2] = True
        added[c, count[c]], added[d, count[d]] = d, c
        count[c] += 1
        count[d] += 1
    return touched


_ADDED = 8


@numba.njit(cache=True, nogil=True)
def _normal(p, q, r):
    ux, uy, uz = q[0] - p[0], q[1] - p[1], q[2] - p[2]
    wx, wy, wz = r[0] - p[0], r[1] - p[1], r[2] - p[2]
    return np.array([uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx])


@numba.njit(cache=True, nogil=True)
def _cos(n1, n2):
    den = np.sqrt(np.sum(n1 * n1) * np.sum(n2 * n2))
    return np.sum(n1 * n2) / den if den > 0 else -1.0
