"""The gate traversal of FACES codec 2 (format 1.3), compiled (numba): both directions.

The traversal is inherently sequential (each step depends on the faces decoded before it), so
it is host code: one compiled loop per direction, the encoder simulating the decoder's state
exactly. Symbols go to numbered streams (spec/apca.md §6.6): the encoder returns them as
(stream, value) pairs in coding order, the decoder takes them stream by stream through a cursor
per stream. Gate state (`_new_state`): per gate its half-edge src → dst, the third corner of
its face and whether it is open; per vertex a list of the gates leaving it and of those entering
it, most recent first; the gates to visit, last in first out (order 0) or a heap by vertex
index (order 1). `_connectivity` imports this module on first use, so `import apca` does not
pay numba's import.
"""

from __future__ import annotations

import numba
import numpy as np

from ._rans_kernel import read_block

# Streams in the kernels' wide layout: S_FACE and S_NEW have N_CTX contexts each, 6 · min(nf[u] −
# 1, 5) + min(nf[v] − 1, 5) (a gate's ends lie on a decoded triangle: nf ≥ 1); a payload merges
# them to (cap + 1)(cap + 2)/2 unordered pairs (`_connectivity.narrow_streams`, spec §6.6).
N_CTX = 36
MAX_CAP = 5
S_FACE = 0  # [0, N_CTX): is there a face across the gate? 0 yes, 1 no (boundary)
S_NEW = N_CTX  # [N_CTX, 2 N_CTX): is its apex new? 0 new, 1 reached before
S_KNOWN = 2 * N_CTX  # which reached vertex: 0 the previous boundary vertex, 1 the next, 2 other
S_OTHER = S_KNOWN + 1  # other reached apex: c − u
S_SLOT = S_OTHER + 1  # [S_SLOT, S_SLOT + N_SLOTS): candidate slot i missed (1) or hit (0)
N_SLOTS = 6
S_RANK = S_SLOT + N_SLOTS  # escape: rank of the new vertex among the unreached, minus ref's
S_SEED = S_RANK + 1  # seed corner: 0 new, 1 reached before
S_SEED_KNOWN = S_SEED + 1  # reached seed corner: c − last
# S_OTHER, S_RANK and S_SEED_KNOWN hold integers r as ±e, e the bit length of |r|; for e ≥ 2
# the e − 1 low bits of |r| go to stream S_MANT + e − 2 (its count follows from the exponents).
S_MANT = S_SEED_KNOWN + 1
MAX_EXP = 28
N_STREAMS = S_MANT + MAX_EXP - 1

# Decoder result codes (0: success).
ERR_STREAM = 1  # a stream ran out, or a symbol is out of its range
ERR_VERTEX = 2  # a vertex index outside [0, V), or a "new" vertex when none is left
ERR_CANDIDATE = 3  # the previous/next boundary vertex named does not exist
ERR_LEFTOVER = 4  # symbols left in a stream after the last face


@numba.njit(cache=True, nogil=True)
def emit_int(sid, val, n, stream, r, mant):
    """Integer r into `stream` as ±(bit length e), for e ≥ 2 its e − 1 low bits into stream
    `mant` + e − 2; returns the new symbol count n."""
    m = abs(r)
    e = 0
    while (m >> e) > 0:
        e += 1
    sid[n], val[n] = stream, e if r >= 0 else -e
    n += 1
    if e >= 2:
        sid[n], val[n] = mant + e - 2, m - (1 << (e - 1))
        n += 1
    return n


@numba.njit(cache=True, nogil=True)
def mantissa_streams(first, remap):
    """The payload stream of each bit length e ≥ 2 (index e), from the wide layout's first
    mantissa stream `first` through `remap` (wide → payload)."""
    out = np.zeros(MAX_EXP + 1, np.int64)
    for e in range(2, MAX_EXP + 1):
        out[e] = remap[first + e - 2]
    return out


@numba.njit(cache=True, nogil=True)
def take_int(values, cur, starts, stream, mants):
    """Inverse of `emit_int`: (r, ok); `stream` is a payload stream and `mants[e]` the payload
    stream of bit length e's low bits (`mantissa_streams`)."""
    if cur[stream] >= starts[stream + 1]:
        return 0, False
    x = values[cur[stream]]
    cur[stream] += 1
    e = abs(x)
    if e <= 1:
        return x, True
    if e > MAX_EXP:
        return 0, False
    s = mants[e]
    if cur[s] >= starts[s + 1]:
        return 0, False
    mant = values[cur[s]]
    cur[s] += 1
    if mant < 0 or mant >= (1 << (e - 1)):
        return 0, False
    m = (1 << (e - 1)) + mant
    return (m if x > 0 else -m), True


@numba.njit(cache=True, nogil=True)
def _context(nf, u, v):
    return min(nf[u] - 1, MAX_CAP) * (MAX_CAP + 1) + min(nf[v] - 1, MAX_CAP)


@numba.njit(cache=True, nogil=True)
def _fen_add(tree, i, d):
    i += 1
    while i < tree.size:
        tree[i] += d
        i += i & -i


@numba.njit(cache=True, nogil=True)
def _fen_prefix(tree, i):
    """Number of unreached vertices with index < i."""
    s = 0
    while i > 0:
        s += tree[i]
        i -= i & -i
    return s


@numba.njit(cache=True, nogil=True)
def _fen_find(tree, k, top):
    """The unreached vertex of rank k (0-based); top = highest power of two ≤ V."""
    pos = 0
    step = top
    while step > 0:
        nxt = pos + step
        if nxt < tree.size and tree[nxt] <= k:
            pos = nxt
            k -= tree[nxt]
        step >>= 1
    return pos


@numba.njit(cache=True, nogil=True)
def _fen_init(n):
    tree = np.zeros(n + 1, np.int64)
    for i in range(1, n + 1):
        tree[i] += 1
        j = i + (i & -i)
        if j <= n:
            tree[j] += tree[i]
    top = 1
    while top * 2 <= n:
        top *= 2
    return tree, top


@numba.njit(cache=True, nogil=True)
def _find_out(out_head, out_next, galive, gdst, p, q):
    """An open gate p → q, or −1; prunes closed gates at the head of p's list."""
    g = out_head[p]
    while g >= 0 and not galive[g]:
        g = out_next[g]
    out_head[p] = g
    while g >= 0:
        if galive[g] and gdst[g] == q:
            return g
        g = out_next[g]
    return -1


@numba.njit(cache=True, nogil=True)
def _latest_in(in_head, in_next, galive, gsrc, u):
    """The source of the most recent open gate entering u, or −1."""
    g = in_head[u]
    while g >= 0 and not galive[g]:
        g = in_next[g]
    in_head[u] = g
    return gsrc[g] if g >= 0 else -1


@numba.njit(cache=True, nogil=True)
def _latest_out(out_head, out_next, galive, gdst, v):
    g = out_head[v]
    while g >= 0 and not galive[g]:
        g = out_next[g]
    out_head[v] = g
    return gdst[g] if g >= 0 else -1


@numba.njit(cache=True, nogil=True)
def _add_edge(p, q, r, st):
    """Face edge p → q (third corner r): glue it to an open gate q → p, else open gate p → q."""
    gsrc, gdst, gopp, galive, out_head, out_next, in_head, in_next, stack, counts = st
    g = _find_out(out_head, out_next, galive, gdst, q, p)
    if g >= 0:
        galive[g] = False
        return
    n = counts[0]
    gsrc[n], gdst[n], gopp[n], galive[n] = p, q, r, True
    out_next[n] = out_head[p]
    out_head[p] = n
    in_next[n] = in_head[q]
    in_head[q] = n
    counts[0] = n + 1
    _push(st, n)


@numba.njit(cache=True, nogil=True)
def _before(gsrc, gdst, g, h):
    """Priority order (order 1): gate g before h by (min index, max index, gate number)."""
    a, b = min(gsrc[g], gdst[g]), min(gsrc[h], gdst[h])
    if a != b:
        return a < b
    a, b = max(gsrc[g], gdst[g]), max(gsrc[h], gdst[h])
    if a != b:
        return a < b
    return g < h


@numba.njit(cache=True, nogil=True)
def _push(st, g):
    gsrc, gdst, stack, counts = st[0], st[1], st[8], st[9]
    i = counts[1]
    counts[1] += 1
    if counts[2] == 0:
        stack[i] = g
        return
    while i > 0:
        parent = (i - 1) >> 1
        if not _before(gsrc, gdst, g, stack[parent]):
            break
        stack[i] = stack[parent]
        i = parent
    stack[i] = g


@numba.njit(cache=True, nogil=True)
def _pop(st):
    """The next gate to visit: the last pushed (order 0) or the first by `_before` (order 1)."""
    gsrc, gdst, stack, counts = st[0], st[1], st[8], st[9]
    counts[1] -= 1
    n = counts[1]
    if counts[2] == 0:
        return stack[n]
    top = stack[0]
    g = stack[n]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= n:
            break
        if child + 1 < n and _before(gsrc, gdst, stack[child + 1], stack[child]):
            child += 1
        if not _before(gsrc, gdst, stack[child], g):
            break
        stack[i] = stack[child]
        i = child
    stack[i] = g
    return top


@numba.njit(cache=True, nogil=True)
def _new_state(n_faces, n_vertices, order):
    m = 3 * n_faces + 3
    return (
        np.zeros(m, np.int64),
        np.zeros(m, np.int64),
        np.zeros(m, np.int64),
        np.zeros(m, np.bool_),
        np.full(n_vertices, -1, np.int64),
        np.zeros(m, np.int64),
        np.full(n_vertices, -1, np.int64),
        np.zeros(m, np.int64),
        np.zeros(m, np.int64),
        np.array([0, 0, order], np.int64),  # gates made, gates queued, visiting order
    )


@numba.njit(cache=True, nogil=True)
def _candidates(u, v, w, last, n_vertices, seen, out):
    """The candidate slots of a new apex across gate u → v (third corner w): −1 where a slot is
    out of range, reached, or repeats an earlier slot."""
    hi, lo = max(u, v), min(u, v)
    out[0], out[1], out[2] = last + 1, hi + 1, u + v - w
    out[3], out[4], out[5] = lo + 1, hi - 1, lo - 1
    for i in range(N_SLOTS):
        c = out[i]
        if c < 0 or c >= n_vertices or seen[c]:
            out[i] = -1
            continue
        for j in range(i):
            if out[j] == c:
                out[i] = -1
                break


@numba.njit(cache=True, nogil=True)
def encode_faces(faces, n_vertices, implicit, order):
    """Symbols of `faces` int64 [T, 3] (spec §6.6): (stream int64 [n], value int64 [n], reach
    int64 [V'], the vertices in the order the traversal reaches them). With `implicit`, the
    faces must already be numbered in reach order (new apexes carry no symbols)."""
    T = faces.shape[0]
    V = n_vertices
    # Half-edges by source vertex (counting sort, stable in face order): the faces across a
    # gate u → v are those listed under v with target u, the lowest face index first.
    ptr = np.zeros(V + 1, np.int64)
    for f in range(T):
        for k in range(3):
            ptr[faces[f, k] + 1] += 1
    for i in range(V):
        ptr[i + 1] += ptr[i]
    fill = ptr[:-1].copy()
    target = np.empty(3 * T, np.int64)
    third = np.empty(3 * T, np.int64)
    owner = np.empty(3 * T, np.int64)
    for f in range(T):
        for k in range(3):
            p = faces[f, k]
            j = fill[p]
            fill[p] += 1
            target[j] = faces[f, (k + 1) % 3]
            third[j] = faces[f, (k + 2) % 3]
            owner[j] = f
    used = np.zeros(T, np.bool_)
    seen = np.zeros(V, np.bool_)
    nf = np.zeros(V, np.int64)
    reach = np.empty(V, np.int64)
    n_reach = 0
    tree, top = _fen_init(V)
    st = _new_state(T, V, order)
    gsrc, gdst, gopp, galive, out_head, out_next, in_head, in_next, stack, counts = st
    sid = np.empty(14 * T + 16, np.int64)
    val = np.empty(14 * T + 16, np.int64)
    n = 0
    last = -1
    cand = np.empty(N_SLOTS, np.int64)
    done = 0
    next_seed = 0
    while done < T:
        if counts[1] == 0:
            while used[next_seed]:
                next_seed += 1
            f = next_seed
            used[f] = True
            done += 1
            for k in range(3):
                c = faces[f, k]
                if seen[c]:
                    sid[n], val[n] = S_SEED, 1
                    n += 1
                    n = emit_int(sid, val, n, S_SEED_KNOWN, c - last, S_MANT)
                    continue
                sid[n], val[n] = S_SEED, 0
                n += 1
                if not implicit:
                    ref = min(last + 1, V)
                    n = emit_int(
                        sid, val, n, S_RANK, _fen_prefix(tree, c) - _fen_prefix(tree, ref), S_MANT
                    )
                seen[c] = True
                _fen_add(tree, c, -1)
                reach[n_reach] = c
                n_reach += 1
                last = c
            a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
            nf[a] += 1
            nf[b] += 1
            nf[c] += 1
            _add_edge(a, b, c, st)
            _add_edge(b, c, a, st)
            _add_edge(c, a, b, st)
            continue
        g = _pop(st)
        if not galive[g]:
            continue
        galive[g] = False
        u, v, w = gsrc[g], gdst[g], gopp[g]
        ctx = _context(nf, u, v)
        found = -1
        for i in range(ptr[v], ptr[v + 1]):
            if target[i] == u and not used[owner[i]]:
                found = i
                break
        if found < 0:
            sid[n], val[n] = S_FACE + ctx, 1
            n += 1
            continue
        sid[n], val[n] = S_FACE + ctx, 0
        n += 1
        used[owner[found]] = True
        done += 1
        c = third[found]
        if not seen[c]:
            sid[n], val[n] = S_NEW + ctx, 0
            n += 1
            if not implicit:
                _candidates(u, v, w, last, V, seen, cand)
                hit = False
                for s in range(N_SLOTS):
                    if cand[s] < 0:
                        continue
                    sid[n], val[n] = S_SLOT + s, 0 if cand[s] == c else 1
                    n += 1
                    if cand[s] == c:
                        hit = True
                        break
                if not hit:
                    ref = min(max(u, v) + 1, V)
                    n = emit_int(
                        sid, val, n, S_RANK, _fen_prefix(tree, c) - _fen_prefix(tree, ref), S_MANT
                    )
            seen[c] = True
            _fen_add(tree, c, -1)
            reach[n_reach] = c
            n_reach += 1
            last = c
        else:
            sid[n], val[n] = S_NEW + ctx, 1
            n += 1
            x = _latest_in(in_head, in_next, galive, gsrc, u)
            y = _latest_out(out_head, out_next, galive, gdst, v)
            if c == x:
                sid[n], val[n] = S_KNOWN, 0
                n += 1
            elif c == y:
                sid[n], val[n] = S_KNOWN, 1
                n += 1
            else:
                sid[n], val[n] = S_KNOWN, 2
                n += 1
                n = emit_int(sid, val, n, S_OTHER, c - u, S_MANT)
        nf[u] += 1
        nf[v] += 1
        nf[c] += 1
        _add_edge(c, v, u, st)
        _add_edge(u, c, v, st)
    return sid[:n], val[:n], reach[:n_reach]


@numba.njit(cache=True, nogil=True)
def read_streams(data, words, st, stated, remap):
    """Every payload stream's block, in payload order, in one compiled call (spec §6.6; the
    Python reader's per-block calls cost as much as the traversal): (values int64, starts
    [n_streams + 1]). The counts not in `stated` follow from the blocks before: NEW[κ] the 0s
    of FACE[κ], KNOWN the 1s of all NEW, OTHER the 2s of KNOWN, SEED_KNOWN the 1s of SEED,
    MANT[e] the values ±e of OTHER, RANK and SEED_KNOWN."""
    n = remap[S_NEW]
    n_streams = remap[-1] + 1
    total = 0
    for c in stated:
        total += c
    # derived counts never exceed the stated ones they come from (one mantissa per integer)
    values = np.empty(5 * total + 16, np.int64)
    starts = np.zeros(n_streams + 1, np.int64)
    at = 0
    b = 0  # payload stream being read
    it = 0  # next stated count

    def block(count, at, b):
        read_block(data, words, st, values, at, count, True)
        starts[b + 1] = at + count
        return at + count, b + 1

    def count_of(first, last, x):
        m = 0
        for i in range(starts[first], starts[last]):
            m += values[i] == x
        return m

    for _ in range(n):  # FACE
        at, b = block(stated[it], at, b)
        it += 1
    for i in range(n):  # NEW
        at, b = block(count_of(i, i + 1, 0), at, b)
    at, b = block(count_of(n, 2 * n, 1), at, b)  # KNOWN
    at, b = block(count_of(b - 1, b, 2), at, b)  # OTHER
    for _ in range(N_SLOTS + 2):  # SLOT, RANK, SEED
        at, b = block(stated[it], at, b)
        it += 1
    at, b = block(count_of(b - 1, b, 1), at, b)  # SEED_KNOWN
    exps = np.zeros(MAX_EXP + 2, np.int64)
    for s in (S_OTHER, S_RANK, S_SEED_KNOWN):
        r = remap[s]
        for i in range(starts[r], starts[r + 1]):
            exps[min(abs(values[i]), MAX_EXP + 1)] += 1
    for e in range(2, MAX_EXP + 1):  # MANT[e]
        at, b = block(exps[e], at, b)
    return values[:at], starts


@numba.njit(cache=True, nogil=True)
def decode_faces(values, starts, remap, n_faces, n_vertices, implicit, order):
    """Faces int32 [T, 3] from the payload streams' symbols (stream s: values[starts[s]:starts[s +
    1]]; wide stream w is payload stream remap[w]), and a result code (0: success, else one of
    ERR_*) with the payload stream it concerns."""
    T = n_faces
    V = n_vertices
    out = np.zeros((T, 3), np.int32)
    cur = starts[:-1].copy()
    mants = mantissa_streams(S_MANT, remap)
    seen = np.zeros(V, np.bool_)
    nf = np.zeros(V, np.int64)
    n_reach = 0
    tree, top = _fen_init(V)
    # `_new_state`'s arrays in int32 (gates < 3 T + 3 < 2^29, vertices < 2^26 by HEAD's
    # limits): half the fresh pages, which cost more than the traversal on some machines
    m = 3 * T + 3
    gsrc, gdst, gopp = np.empty(m, np.int32), np.empty(m, np.int32), np.empty(m, np.int32)
    galive = np.empty(m, np.bool_)
    out_next, in_next, stack = np.empty(m, np.int32), np.empty(m, np.int32), np.empty(m, np.int32)
    out_head, in_head = np.full(V, -1, np.int32), np.full(V, -1, np.int32)
    counts = np.array([0, 0, order], np.int64)  # gates made, gates queued, visiting order
    cand = np.empty(N_SLOTS, np.int64)
    last = -1
    done = 0
    corner = np.empty(3, np.int64)

    # The gate steps as closures over the state arrays, not the module's helpers (the encoder's):
    # numba counts a reference to every array passed to a call or taken from the state tuple,
    # two atomic operations each, which cost three times the traversal's own work; arrays a
    # closure captures are not counted.
    def before(g, h):
        a, b = min(gsrc[g], gdst[g]), min(gsrc[h], gdst[h])
        if a != b:
            return a < b
        a, b = max(gsrc[g], gdst[g]), max(gsrc[h], gdst[h])
        if a != b:
            return a < b
        return g < h

    def push(g):
        i = counts[1]
        counts[1] += 1
        if counts[2] == 0:
            stack[i] = g
            return
        while i > 0:
            parent = (i - 1) >> 1
            if not before(g, stack[parent]):
                break
            stack[i] = stack[parent]
            i = parent
        stack[i] = g

    def pop():
        counts[1] -= 1
        n = counts[1]
        if counts[2] == 0:
            return stack[n]
        first = stack[0]
        g = stack[n]
        i = 0
        while True:
            child = 2 * i + 1
            if child >= n:
                break
            if child + 1 < n and before(stack[child + 1], stack[child]):
                child += 1
            if not before(stack[child], g):
                break
            stack[i] = stack[child]
            i = child
        stack[i] = g
        return first

    def reach(c):
        seen[c] = True
        i = c + 1
        while i < tree.size:
            tree[i] -= 1
            i += i & -i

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

    def add_edge(p, q, r):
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
        gsrc[n], gdst[n], gopp[n], galive[n] = p, q, r, True
        out_next[n] = out_head[p]
        out_head[p] = n
        in_next[n] = in_head[q]
        in_head[q] = n
        counts[0] = n + 1
        push(n)

    while done < T:
        if counts[1] == 0:
            for k in range(3):
                s = remap[S_SEED]
                if cur[s] >= starts[s + 1]:
                    return out, ERR_STREAM, s
                flag = values[cur[s]]
                cur[s] += 1
                if flag == 1:
                    s = remap[S_SEED_KNOWN]
                    r, ok = take_int(values, cur, starts, s, mants)
                    if not ok:
                        return out, ERR_STREAM, s
                    c = last + r
                    if c < 0 or c >= V or not seen[c]:
                        return out, ERR_VERTEX, s
                elif flag == 0:
                    if n_reach >= V:
                        return out, ERR_VERTEX, s
                    if implicit:
                        c = n_reach
                    else:
                        s = remap[S_RANK]
                        r, ok = take_int(values, cur, starts, s, mants)
                        if not ok:
                            return out, ERR_STREAM, s
                        rank = _fen_prefix(tree, min(last + 1, V)) + r
                        if rank < 0 or rank >= V - n_reach:
                            return out, ERR_VERTEX, s
                        c = _fen_find(tree, rank, top)
                    reach(c)
                    n_reach += 1
                    last = c
                else:
                    return out, ERR_STREAM, s
                corner[k] = c
            a, b, c = corner[0], corner[1], corner[2]
            out[done, 0], out[done, 1], out[done, 2] = a, b, c
            done += 1
            nf[a] += 1
            nf[b] += 1
            nf[c] += 1
            add_edge(a, b, c)
            add_edge(b, c, a)
            add_edge(c, a, b)
            continue
        g = pop()
        if not galive[g]:
            continue
        galive[g] = False
        u, v, w = gsrc[g], gdst[g], gopp[g]
        ctx = min(nf[u] - 1, MAX_CAP) * (MAX_CAP + 1) + min(nf[v] - 1, MAX_CAP)
        s = remap[S_FACE + ctx]
        if cur[s] >= starts[s + 1]:
            return out, ERR_STREAM, s
        flag = values[cur[s]]
        cur[s] += 1
        if flag == 1:
            continue
        if flag != 0:
            return out, ERR_STREAM, s
        s = remap[S_NEW + ctx]
        if cur[s] >= starts[s + 1]:
            return out, ERR_STREAM, s
        flag = values[cur[s]]
        cur[s] += 1
        if flag == 0:
            if n_reach >= V:
                return out, ERR_VERTEX, s
            c = -1
            if implicit:
                c = n_reach
            else:
                _candidates(u, v, w, last, V, seen, cand)
                for k in range(N_SLOTS):
                    if cand[k] < 0:
                        continue
                    s = remap[S_SLOT + k]
                    if cur[s] >= starts[s + 1]:
                        return out, ERR_STREAM, s
                    miss = values[cur[s]]
                    cur[s] += 1
                    if miss == 0:
                        c = cand[k]
                        break
                    if miss != 1:
                        return out, ERR_STREAM, s
                if c < 0:
                    s = remap[S_RANK]
                    r, ok = take_int(values, cur, starts, s, mants)
                    if not ok:
                        return out, ERR_STREAM, s
                    ref = min(max(u, v) + 1, V)
                    rank = _fen_prefix(tree, ref) + r
                    if rank < 0 or rank >= V - n_reach:
                        return out, ERR_VERTEX, s
                    c = _fen_find(tree, rank, top)
            reach(c)
            n_reach += 1
            last = c
        elif flag == 1:
            s = remap[S_KNOWN]
            if cur[s] >= starts[s + 1]:
                return out, ERR_STREAM, s
            kind = values[cur[s]]
            cur[s] += 1
            if kind == 0:
                c = latest_in(u)
                if c < 0:
                    return out, ERR_CANDIDATE, s
            elif kind == 1:
                c = latest_out(v)
                if c < 0:
                    return out, ERR_CANDIDATE, s
            elif kind == 2:
                s = remap[S_OTHER]
                r, ok = take_int(values, cur, starts, s, mants)
                if not ok:
                    return out, ERR_STREAM, s
                c = u + r
                if c < 0 or c >= V or not seen[c]:
                    return out, ERR_VERTEX, s
            else:
                return out, ERR_STREAM, s
        else:
            return out, ERR_STREAM, s
        out[done, 0], out[done, 1], out[done, 2] = v, u, c
        done += 1
        nf[u] += 1
        nf[v] += 1
        nf[c] += 1
        add_edge(c, v, u)
        add_edge(u, c, v)
    for s in range(starts.size - 1):
        if cur[s] != starts[s + 1]:
            return out, ERR_LEFTOVER, s
    return out, 0, -1
