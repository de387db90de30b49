"""The vertex sweep of FACES codec 4 (format 1.5), compiled (numba): both directions.

The vertices are visited in index order; each triangle is coded once, when its largest index v
arrives, as part of a fan around v (spec/apca.md §6.6.1). A fan starts at an open edge of the
triangles coded so far, named by its rank among the boundary edges near an anchor (v − 1, or
the end of the last fan), and turns around v across the next open edge; what the boundary
cannot name is coded as index differences. The gate lists of `_connectivity_kernel` hold the
open edges. `_connectivity` imports this module on first use, so `import apca` does not pay
numba's import.
"""

from __future__ import annotations

import numba
import numpy as np

from ._connectivity_kernel import (
    MAX_EXP,
    _add_edge,
    _latest_in,
    _latest_out,
    _new_state,
    emit_int,
    mantissa_streams,
    take_int,
)

N_COUNT = 16  # COUNT[4 · min(n[v − 1], 3) + min(n[v − 2], 3)]: n[v] − n[v − 1]
# A fan's start: its rank j among the boundary positions from the anchor, in unary over
# BD[3 · i + κ] (i < N_UNARY; 0 stop at j = i, 1 go on), κ = min(previous fan's j, 2) (2 after
# an escape), then FAR: 0 escape, else j − N_UNARY + 1.
N_BDC = 3
N_UNARY = 4
N_MORE = 3  # MORE[min(left, 3) − 1]: 0 the fan turns on, 1 a new fan starts
S_COUNT = 0
S_BD = S_COUNT + N_COUNT
S_FAR = S_BD + N_BDC * N_UNARY
S_MORE = S_FAR + 1
S_CSEL = S_MORE + N_MORE  # the fan's next corner: 0 the latest open source into b, 1 coded
S_A = S_CSEL + 1  # escape: v − a
S_B = S_A + 1  # escape: b − a
S_C = S_B + 1  # coded next corner: c − b
S_MANT = S_C + 1  # A, B, C hold ±e (e the bit length); e ≥ 2: low e − 1 bits in S_MANT + e − 2
N_STREAMS = S_MANT + MAX_EXP - 1
N_STATED = N_COUNT + N_BDC + N_MORE  # COUNT, BD[κ] (i = 0) and MORE state their counts
WALK = 24  # boundary steps each way from the anchor

ERR_STREAM = 1  # a stream ran out or holds a value outside its range
ERR_VERTEX = 2  # a corner outside [0, v], or triangle counts that do not add up to T
ERR_BOUNDARY = 3  # a boundary position or open edge that does not exist
ERR_LEFTOVER = 4  # symbols left in a stream after the last vertex


@numba.njit(cache=True, nogil=True)
def _has_open(st, x):
    if x < 0:
        return False
    gsrc, gdst, galive, out_head, out_next, in_head, in_next = (
        st[0],
        st[1],
        st[3],
        st[4],
        st[5],
        st[6],
        st[7],
    )
    return (
        _latest_out(out_head, out_next, galive, gdst, x) >= 0
        or _latest_in(in_head, in_next, galive, gsrc, x) >= 0
    )


@numba.njit(cache=True, nogil=True)
def _step(st, p, forward):
    """The open edge from p along the boundary: its other end (forward p → q, else q → p)."""
    gsrc, gdst, galive, out_head, out_next, in_head, in_next = (
        st[0],
        st[1],
        st[3],
        st[4],
        st[5],
        st[6],
        st[7],
    )
    if forward:
        return _latest_out(out_head, out_next, galive, gdst, p)
    return _latest_in(in_head, in_next, galive, gsrc, p)


@numba.njit(cache=True, nogil=True)
def _scan(st, x, want, src, dst):
    """The boundary positions from anchor x: forward edges p → OUT(p) and backward edges IN(q)
    → q, WALK steps each way in lockstep (forward first), each walk ending at a dead end or back
    at x; ranked 0, 1, … as met. With want ≥ 0: (want, edge of that rank) or (−1, −1, −1) if
    it does not exist; else (the rank of edge src → dst, src, dst) or (−1, −1, −1)."""
    if x < 0:
        return -1, -1, -1
    rank = 0
    p, live = x, True
    r, rlive = x, True
    for _ in range(WALK):
        if live:
            q = _step(st, p, True)
            if q < 0:
                live = False
            else:
                if rank == want or (want < 0 and p == src and q == dst):
                    return rank, p, q
                rank += 1
                p = q
                live = p != x
        if rlive:
            q = _step(st, r, False)
            if q < 0:
                rlive = False
            else:
                if rank == want or (want < 0 and q == src and r == dst):
                    return rank, q, r
                rank += 1
                r = q
                rlive = r != x
        if not live and not rlive:
            break
    return -1, -1, -1


@numba.njit(cache=True, nogil=True)
def _add_triangle(st, v, a, b):
    _add_edge(v, a, b, st)
    _add_edge(a, b, v, st)
    _add_edge(b, v, a, st)


@numba.njit(cache=True, nogil=True)
def encode_faces(faces, n_vertices):
    """Symbols of `faces` int64 [T, 3] (spec §6.7): (stream int64 [n], value int64 [n]) in
    coding order."""
    T = faces.shape[0]
    V = n_vertices
    # Triangles by largest index, rotated to start there (counting sort, stable in face order).
    ptr = np.zeros(V + 1, np.int64)
    top = np.empty(T, np.int64)
    for f in range(T):
        k = 0
        for j in range(1, 3):
            if faces[f, j] > faces[f, k]:
                k = j
        top[f] = k
        ptr[faces[f, k] + 1] += 1
    for i in range(V):
        ptr[i + 1] += ptr[i]
    fill = ptr[:-1].copy()
    ta = np.empty(T, np.int64)
    tb = np.empty(T, np.int64)
    for f in range(T):
        k = top[f]
        j = fill[faces[f, k]]
        fill[faces[f, k]] += 1
        ta[j] = faces[f, (k + 1) % 3]
        tb[j] = faces[f, (k + 2) % 3]
    used = np.zeros(T, np.bool_)
    st = _new_state(T, V, 0)
    gsrc, galive, in_head, in_next = st[0], st[3], st[6], st[7]
    sid = np.empty(10 * T + V + 16, np.int64)
    val = np.empty(10 * T + V + 16, np.int64)
    n = 0
    p1, p2, pbd, last = 0, 0, 0, -1
    for v in range(V):
        lo, hi = ptr[v], ptr[v + 1]
        count = hi - lo
        sid[n], val[n] = S_COUNT + 4 * min(p1, 3) + min(p2, 3), count - p1
        n += 1
        p2, p1 = p1, count
        left = count
        while left > 0:
            # A fan starts at a triangle that no other one at v turns into.
            t = -1
            for i in range(lo, hi):
                if used[i]:
                    continue
                if t < 0:
                    t = i
                first = True
                for j in range(lo, hi):
                    if not used[j] and j != i and tb[j] == ta[i]:
                        first = False
                        break
                if first:
                    t = i
                    break
            a, b = ta[t], tb[t]
            x = v - 1 if _has_open(st, v - 1) else last
            j, _, _ = _scan(st, x, -1, b, a)
            for i in range(N_UNARY):
                sid[n], val[n] = S_BD + N_BDC * i + pbd, 0 if j == i else 1
                n += 1
                if j == i:
                    break
            if j < 0 or j >= N_UNARY:
                sid[n], val[n] = S_FAR, 0 if j < 0 else j - N_UNARY + 1
                n += 1
            pbd = 2 if j < 0 else min(j, 2)
            if j < 0:
                n = emit_int(sid, val, n, S_A, v - a, S_MANT)
                n = emit_int(sid, val, n, S_B, b - a, S_MANT)
            while True:
                used[t] = True
                left -= 1
                _add_triangle(st, v, a, b)
                if left == 0:
                    break
                t = -1
                for j in range(lo, hi):
                    if not used[j] and ta[j] == b:
                        t = j
                        break
                sid[n], val[n] = S_MORE + min(left, 3) - 1, 1 if t < 0 else 0
                n += 1
                if t < 0:
                    break
                c = tb[t]
                if _latest_in(in_head, in_next, galive, gsrc, b) == c:
                    sid[n], val[n] = S_CSEL, 0
                    n += 1
                else:
                    sid[n], val[n] = S_CSEL, 1
                    n += 1
                    n = emit_int(sid, val, n, S_C, c - b, S_MANT)
                a, b = b, c
            last = b
    return sid[:n], val[:n]


@numba.njit(cache=True, nogil=True)
def decode_faces(values, starts, n_faces, n_vertices):
    """Faces int32 [T, 3] from the payload streams' symbols (stream s: values[starts[s]:starts[s +
    1]]), a result code (0: success, else one of ERR_*) and the stream it concerns."""
    T = n_faces
    V = n_vertices
    out = np.zeros((T, 3), np.int32)
    cur = starts[:-1].copy()
    mants = mantissa_streams(S_MANT, np.arange(N_STREAMS))
    gsrc, gdst, _, galive, out_head, out_next, in_head, in_next, _, counts = _new_state(T, V, 0)

    # The boundary steps as closures over the gate arrays, not the module's helpers (which the
    # encoder uses): numba counts a reference to every array passed to a call or taken from the
    # state tuple, two atomic operations each, and a scan makes up to 2 · WALK steps.
    def latest_in(u):
        g = in_head[u]
        while g >= 0 and not galive[g]:
            g = in_next[g]
        in_head[u] = g
        return gsrc[g] if g >= 0 else -1

    def latest_out(v):
        g = out_head[v]
        while g >= 0 and not galive[g]:
            g = out_next[g]
        out_head[v] = g
        return gdst[g] if g >= 0 else -1

    def has_open(x):
        return x >= 0 and (latest_out(x) >= 0 or latest_in(x) >= 0)

    def scan(x, want):
        """`_scan(st, x, want, −1, −1)`: (want, the edge of that rank) or (−1, −1, −1)."""
        if x < 0:
            return -1, -1, -1
        rank = 0
        p, live = x, True
        r, rlive = x, True
        for _ in range(WALK):
            if live:
                q = latest_out(p)
                if q < 0:
                    live = False
                else:
                    if rank == want:
                        return rank, p, q
                    rank += 1
                    p = q
                    live = p != x
            if rlive:
                q = latest_in(r)
                if q < 0:
                    rlive = False
                else:
                    if rank == want:
                        return rank, q, r
                    rank += 1
                    r = q
                    rlive = r != x
            if not live and not rlive:
                break
        return -1, -1, -1

    def add_edge(p, q):
        """`_add_edge` without the visiting stack, which the sweep does not use."""
        g = out_head[q]
        while g >= 0 and not galive[g]:
            g = out_next[g]
        out_head[q] = g
        while g >= 0:
            if galive[g] and gdst[g] == p:
                galive[g] = False
                return
            g = out_next[g]
        n = counts[0]
        gsrc[n], gdst[n], galive[n] = p, q, True
        out_next[n] = out_head[p]
        out_head[p] = n
        in_next[n] = in_head[q]
        in_head[q] = n
        counts[0] = n + 1

    done = 0
    p1, p2, pbd, last = 0, 0, 0, -1
    for v in range(V):
        s = S_COUNT + 4 * min(p1, 3) + min(p2, 3)
        if cur[s] >= starts[s + 1]:
            return out, ERR_STREAM, s
        count = p1 + values[cur[s]]
        cur[s] += 1
        if count < 0 or count > T - done:
            return out, ERR_VERTEX, s
        p2, p1 = p1, count
        left = count
        while left > 0:
            x = v - 1 if has_open(v - 1) else last
            j = -1
            for i in range(N_UNARY):
                s = S_BD + N_BDC * i + pbd
                if cur[s] >= starts[s + 1]:
                    return out, ERR_STREAM, s
                go = values[cur[s]]
                cur[s] += 1
                if go == 0:
                    j = i
                    break
                if go != 1:
                    return out, ERR_STREAM, s
            if j < 0:
                s = S_FAR
                if cur[s] >= starts[s + 1]:
                    return out, ERR_STREAM, s
                far = values[cur[s]]
                cur[s] += 1
                if far < 0 or far > 2 * WALK:
                    return out, ERR_STREAM, s
                j = far + N_UNARY - 1 if far > 0 else -1
            pbd = 2 if j < 0 else min(j, 2)
            if j < 0:
                r, ok = take_int(values, cur, starts, S_A, mants)
                if not ok:
                    return out, ERR_STREAM, S_A
                a = v - r
                r, ok = take_int(values, cur, starts, S_B, mants)
                if not ok:
                    return out, ERR_STREAM, S_B
                b = a + r
                if a < 0 or a > v or b < 0 or b > v:
                    return out, ERR_VERTEX, S_B
            else:
                j, b, a = scan(x, j)
                if j < 0:
                    return out, ERR_BOUNDARY, s
            while True:
                out[done, 0], out[done, 1], out[done, 2] = v, a, b
                done += 1
                left -= 1
                add_edge(v, a)
                add_edge(a, b)
                add_edge(b, v)
                if left == 0:
                    break
                s = S_MORE + min(left, 3) - 1
                if cur[s] >= starts[s + 1]:
                    return out, ERR_STREAM, s
                more = values[cur[s]]
                cur[s] += 1
                if more == 1:
                    break
                if more != 0:
                    return out, ERR_STREAM, s
                s = S_CSEL
                if cur[s] >= starts[s + 1]:
                    return out, ERR_STREAM, s
                kind = values[cur[s]]
                cur[s] += 1
                if kind == 0:
                    c = latest_in(b)
                    if c < 0:
                        return out, ERR_BOUNDARY, s
                elif kind == 1:
                    r, ok = take_int(values, cur, starts, S_C, mants)
                    if not ok:
                        return out, ERR_STREAM, S_C
                    c = b + r
                    if c < 0 or c > v:
                        return out, ERR_VERTEX, S_C
                else:
                    return out, ERR_STREAM, s
                a, b = b, c
            last = b
    if done != T:
        return out, ERR_VERTEX, S_COUNT
    for s in range(starts.size - 1):
        if cur[s] != starts[s + 1]:
            return out, ERR_LEFTOVER, s
    return out, 0, -1
