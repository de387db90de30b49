"""The rANS coder and model quantisation of entropy codecs 2 and 3, compiled (numba).

Bit-exact with constriction 0.5's `stack.AnsCoder` (32-bit words, 64-bit state) and its
`Categorical(perfect=False)` model (`from_floating_point_probabilities_fast`, 24-bit
precision), which wrote the format's first files and stays the test oracle (spec/apca.md §6.3
restates both). Compiled so that a whole payload decodes in one call: the Python stage called
the library once per block (tens of thousands of times per file) and spent more time there than
in reconstruction.

A reader's state is a small int64 array `st` (header position, header end, next word, ANS
state as a bit pattern) so that the Python `BlockReader` and the whole-payload kernels share
one implementation. Errors raise ValueError with a fixed message; `st[POS]` holds the header
position for the caller's ApcaFormatError.

based on: Duda, "Asymmetric numeral systems", arXiv:1311.2540, 2013; Bamler, "Understanding
entropy coding with asymmetric numeral systems (ANS)", arXiv:2201.01741, 2022.
"""

from __future__ import annotations

import numba
import numpy as np

from ._rans import MAX_MAGNITUDE, RAW_SIZE, RHO

PRECISION = 24
SLOT_BITS = 8  # decoding's slot table: 2^8 entries per model
POS, END, WORD, STATE = 0, 1, 2, 3  # fields of a reader's state array
_LOW = np.uint64(1 << 32)  # the decoder refills below 2^32
_MASK = np.uint64((1 << PRECISION) - 1)
_RHO = np.array(RHO, np.uint64)


@numba.njit(cache=True, nogil=True)
def magnitudes(j, top):
    """g(m) = max(1, ⌊2^31 · ρ_j^(m−1)⌋) for m = 1..top (uint64), by binary powering: the
    powering of e = m − 1 multiplies by r^(2^b) for its set bits b, lowest first, so its last
    step is its highest bit's and acc(e) = ⌊acc(e − 2^b) · r^(2^b) / 2^32⌋ (b = e's highest
    bit) gives the same integers in O(1) each."""
    g = np.empty(top, np.uint64)
    _magnitudes_into(j, top, g)
    return g


@numba.njit(cache=True, nogil=True)
def _magnitudes_into(j, top, g):
    """`magnitudes` into g[:top] (the powers first, then each raised to at least 1)."""
    if top == 0:
        return
    g[0] = np.uint64(1 << 31)
    r = _RHO[j] << np.uint64(16)
    bit = 1
    for e in range(1, top):
        if e == bit << 1:
            bit <<= 1
            r = (r * r) >> np.uint64(32)
        g[e] = (g[e - bit] * r) >> np.uint64(32)
    for e in range(top):
        if g[e] == 0:
            g[e] = np.uint64(1)


@numba.njit(cache=True, nogil=True)
def probabilities(z, j, top, s):
    """P(v) for v = −top..top (float64, the operations and order of spec §6.3/§6.5); s < 0:
    codec 2's symmetric model, else codec 3's sign index."""
    p = np.empty(2 * top + 1, np.float64)
    _probabilities_into(z, j, top, s, np.empty(top, np.uint64), p)
    return p


@numba.njit(cache=True, nogil=True)
def _probabilities_into(z, j, top, s, g, p):
    """`probabilities` into p[:2 · top + 1], g[:top] scratch for the magnitudes."""
    _magnitudes_into(j, top, g)
    total = np.uint64(0)
    for m in range(top):
        total += g[m]
    p0 = (z + 0.5) / 4096.0
    p[top] = p0
    if s < 0:
        den = float(2 * total)
        for m in range(top):
            v = (float(g[m]) * (1.0 - p0)) / den
            p[top + 1 + m] = v
            p[top - 1 - m] = v
    else:
        den = float(128 * total)
        for m in range(top):
            lift = float(g[m]) * (1.0 - p0)
            p[top + 1 + m] = lift * (2 * s + 1) / den
            p[top - 1 - m] = lift * (127 - 2 * s) / den


@numba.njit(cache=True, nogil=True)
def quantise(p):
    """constriction 0.5's fast quantisation: cdf[i] = ⌊(Σ_{i'<i} p) · scale⌋ + i with scale =
    (2^24 − n) / Σ p (sequential binary64 sums), cdf[n] = 2^24 (uint32 [n + 1]); every symbol
    keeps a frequency ≥ 1."""
    cdf = np.empty(p.size + 1, np.uint32)
    _quantise_into(p, p.size, cdf, 0)
    return cdf


@numba.njit(cache=True, nogil=True)
def _quantise_into(p, n, cdf, c0):
    """`quantise` of p[:n] into cdf[c0:c0 + n + 1]."""
    total = 0.0
    for i in range(n):
        total += p[i]
    scale = float((1 << PRECISION) - n) / total
    acc = 0.0
    for i in range(n):
        cdf[c0 + i] = np.uint32(np.uint64(acc * scale) + np.uint64(i))
        acc += p[i]
    cdf[c0 + n] = 1 << PRECISION


@numba.njit(cache=True, nogil=True)
def model_cdf(z, j, top, s):
    """The quantised model of one model word over symbols 0..2·top (value + top)."""
    return quantise(probabilities(z, j, top, s))


@numba.njit(cache=True, nogil=True)
def _model_into(z, j, top, s, g, p, cdf, c0):
    """`model_cdf` into cdf[c0:c0 + 2 · top + 2] with scratch g, p (no allocation: a basis
    row builds one model per class)."""
    _probabilities_into(z, j, top, s, g, p)
    _quantise_into(p, 2 * top + 1, cdf, c0)


@numba.njit(cache=True, nogil=True)
def encode(symbols, cdfs, cdf_at, run_at, words):
    """Code all runs into `words` (uint32, room for 2 + symbols.size words) and return the word
    count: run r is symbols[run_at[r]:run_at[r + 1]] (values 0..n−1) under the cdf stored at
    cdfs[cdf_at[r]:cdf_at[r + 1]]. The decoder pops the runs in order, so they are pushed last
    symbol first (constriction's `encode_reverse` of the runs in reverse)."""
    state = np.uint64(0)
    n = 0
    for r in range(run_at.size - 2, -1, -1):
        c0 = cdf_at[r]
        for i in range(run_at[r + 1] - 1, run_at[r] - 1, -1):
            x = symbols[i]
            left = np.uint64(cdfs[c0 + x])
            freq = np.uint64(cdfs[c0 + x + 1]) - left
            if (state >> np.uint64(64 - PRECISION)) >= freq:
                words[n] = np.uint32(state & np.uint64(0xFFFFFFFF))
                n += 1
                state >>= np.uint64(32)
            state = ((state // freq) << np.uint64(PRECISION)) | (left + state % freq)
    if state >> np.uint64(32):
        words[n] = np.uint32(state & np.uint64(0xFFFFFFFF))
        words[n + 1] = np.uint32(state >> np.uint64(32))
        n += 2
    elif state:
        words[n] = np.uint32(state)
        n += 1
    return n


@numba.njit(cache=True, nogil=True)
def start(words, st):
    """Initial state: pop words from the end until the state reaches 2^32 (at most two)."""
    w = words.size
    state = np.uint64(0)
    if w:
        state = np.uint64(words[w - 1])
        w -= 1
        if w:
            state = (state << np.uint64(32)) | np.uint64(words[w - 1])
            w -= 1
    st[WORD] = w
    st[STATE] = np.int64(state)


@numba.njit(cache=True, nogil=True, inline="always")
def _slots(cdfs, c0, n, tabs, t0):
    """tabs[t0 + i] = the symbol holding quantile i · 2^(24 − SLOT_BITS), for the n-symbol cdf
    at cdfs[c0:]: decoding starts its search there (a few steps at most for likely symbols)."""
    s = 0
    for i in range(1 << SLOT_BITS):
        lo = np.uint32(i << (PRECISION - SLOT_BITS))
        while cdfs[c0 + s + 1] <= lo:
            s += 1
        tabs[t0 + i] = s


@numba.njit(cache=True, nogil=True, inline="always")
def _pop(words, w, state, cdfs, c0, tabs, t0):
    """One symbol under the cdf at cdfs[c0:] (slot table at tabs[t0:]): (symbol, words left,
    state), spec §6.3.3."""
    q = state & np.uint64((1 << PRECISION) - 1)
    s = tabs[t0 + np.int64(q >> np.uint64(PRECISION - SLOT_BITS))]
    while np.uint64(cdfs[c0 + s + 1]) <= q:
        s += 1
    left = np.uint64(cdfs[c0 + s])
    state = (state >> np.uint64(PRECISION)) * (np.uint64(cdfs[c0 + s + 1]) - left) + (q - left)
    if state < _LOW and w > 0:
        w -= 1
        state = (state << np.uint64(32)) | np.uint64(words[w])
    return s, w, state


@numba.njit(cache=True, nogil=True)
def decode_into(words, st, cdf, top, out, at, n, sign):
    """Pop n symbols under `cdf` into out[at:at + n] as values (symbol − top) · sign."""
    tabs = np.empty(1 << SLOT_BITS, np.int64)
    _slots(cdf, 0, cdf.size - 1, tabs, 0)
    w = st[WORD]
    state = np.uint64(st[STATE])
    for i in range(n):
        s, w, state = _pop(words, w, state, cdf, 0, tabs, 0)
        out[at + i] = (s - top) * sign
    st[WORD] = w
    st[STATE] = np.int64(state)


@numba.njit(cache=True, nogil=True)
def varint(data, words, st):
    value, shift = 0, 0
    while True:
        if st[POS] >= st[END] or shift > 35:
            raise ValueError("block header truncated or overlong varint")
        byte = np.int64(data[st[POS]])
        st[POS] += 1
        value |= (byte & 0x7F) << shift
        shift += 7
        if not byte & 0x80:
            if value >= np.int64(1) << 32:
                raise ValueError("varint value exceeds 32 bits")
            return value


@numba.njit(cache=True, nogil=True)
def raw_into(data, words, st, out, at, n):
    """n zigzag varints from the header area into out[at:at + n]."""
    if n > st[END] - st[POS]:
        raise ValueError("zigzag varints cannot fit in the header bytes left")
    for i in range(n):
        u = varint(data, words, st)
        out[at + i] = (u >> 1) ^ -(u & 1)


@numba.njit(cache=True, nogil=True)
def model_word(data, words, st, top, skew):
    """The 3-byte model word after a bound L = top: its quantised cdf."""
    z, j, s = _model_fields(data, st, skew)
    return model_cdf(z, j, top, s)


@numba.njit(cache=True, nogil=True)
def _model_fields(data, st, skew):
    """(z, j, s) of the 3-byte model word at the header position (s = −1 without skew)."""
    if st[POS] + 3 > st[END]:
        raise ValueError("expected a 3-byte block model, got end of header")
    p = st[POS]
    word = np.int64(data[p]) | (np.int64(data[p + 1]) << 8) | (np.int64(data[p + 2]) << 16)
    z, j, s = word & 0xFFF, word >> 12, -1
    if skew:
        j, s = j & 63, word >> 18
    if j >= 64:
        raise ValueError("expected decay index < 64")
    st[POS] += 3
    return z, j, s


@numba.njit(cache=True, nogil=True)
def read_block(data, words, st, out, at, n, skew):
    """One block of n values into out[at:at + n] (spec §6.3)."""
    if n <= RAW_SIZE:
        raw_into(data, words, st, out, at, n)
        return
    top = varint(data, words, st)
    if top > MAX_MAGNITUDE:
        raw_into(data, words, st, out, at, n)
    elif top == 0:
        out[at : at + n] = 0
    else:
        decode_into(words, st, model_word(data, words, st, top, skew), top, out, at, n, 1)


@numba.njit(cache=True, nogil=True)
def read_blocks(data, words, st, sizes, skew):
    """Blocks of the given sizes, concatenated (int64)."""
    total = 0
    for n in sizes:
        total += n
    out = np.empty(total, np.int64)
    at = 0
    for n in sizes:
        read_block(data, words, st, out, at, n, skew)
        at += n
    return out


@numba.njit(cache=True, nogil=True)
def read_bases2(data, words, st, k, v, edges, rows):
    """Codec 2 basis rows of one axis into rows [k, V]: per row, 5 context blocks by the
    decayed activity of the rows before (spec §6.4)."""
    activity = np.zeros(v, np.int64)
    n_classes = edges.size + 1
    cls = np.empty(v, np.int64)
    counts = np.zeros(n_classes, np.int64)
    buf = np.empty(v, np.int64)
    for i in range(k):
        counts[:] = 0
        for p in range(v):
            c = 0
            while c < edges.size and edges[c] <= activity[p]:
                c += 1
            cls[p] = c
            counts[c] += 1
        for c in range(n_classes):
            read_block(data, words, st, buf, 0, counts[c], False)
            t = 0
            for p in range(v):
                if cls[p] == c:
                    rows[i, p] = buf[t]
                    t += 1
        for p in range(v):
            activity[p] = (activity[p] >> 1) + abs(rows[i, p])


PARENT_WIDTH = 3  # parents kept in read_bases3's fixed-width table (most vertices have ≤ 3)


@numba.njit(cache=True, nogil=True)
def read_bases3(data, words, st, k, order, bounds, ptr, parents, edges, activity, rows):
    """Codec 3 context rows of one axis into rows [k, V] (level order; spec §6.5). order: the
    vertices in level order, bounds: the level starts in it; vertex order[i]'s parents are
    parents[ptr[i]:ptr[i + 1]] (none, or the pad V, at level 0); activity int64 [V] by vertex,
    updated after each row. Works on level positions throughout (parents mapped to their
    positions), so a row is written straight into rows[i].

    Per level, one pass sorts the vertices into per-class lists as it computes their classes
    (their parents are a level up, so all are known), then each class's list is popped in
    order: no scan of the level per class. The parents sit in a table PARENT_WIDTH wide, padded
    with the zero pad (adding 0 changes neither the sum nor the largest magnitude), so the
    common case has no loop; the rest are read from the compressed rows."""
    v = order.size
    n_classes = edges.size + 1
    at = np.empty(v + 1, np.int64)  # level position of each vertex; the pad V → v
    for t in range(v):
        at[order[t]] = t
    at[v] = v
    par = np.full((v, PARENT_WIDTH), v, np.int32)  # positions: V ≤ 2^26 (HEAD)
    for t in range(v):
        for j in range(ptr[t], min(ptr[t + 1], ptr[t] + PARENT_WIDTH)):
            par[t, j - ptr[t]] = at[parents[j]]
    act = np.empty(v, np.int64)
    for t in range(v):
        act[t] = activity[order[t]]
    last = edges[-1] + 1
    lut = np.empty(last + 1, np.int64)  # class of t ≤ the last edge; above it, the last
    for x in range(lut.size):
        c = 0
        while c < edges.size and edges[c] <= x:
            c += 1
        lut[x] = c
    widest = 0
    for ell in range(bounds.size - 1):
        widest = max(widest, bounds[ell + 1] - bounds[ell])
    rv = np.zeros(v + 1, np.int64)  # rv[v] = 0: the pad
    sign = np.empty(v, np.int64)
    members = np.empty((n_classes, widest), np.int32)  # per class, its level positions
    tops = np.zeros(n_classes, np.int64)
    counts = np.zeros(n_classes, np.int64)
    cdf_at = np.zeros(n_classes + 1, np.int64)
    cdfs = np.empty(n_classes * (2 * MAX_MAGNITUDE + 2), np.uint32)
    tabs = np.empty(n_classes << SLOT_BITS, np.int64)
    g_scratch = np.empty(MAX_MAGNITUDE, np.uint64)
    p_scratch = np.empty(2 * MAX_MAGNITUDE + 1, np.float64)
    for i in range(k):
        row = rows[i]
        top = varint(data, words, st)
        if top > MAX_MAGNITUDE:
            raw_into(data, words, st, row, 0, v)
        elif top == 0:
            row[:] = 0
        else:
            for c in range(n_classes):
                tops[c] = varint(data, words, st)
                if tops[c] > top:
                    raise ValueError("a class bound L_c above its row's bound L")
                cdf_at[c + 1] = cdf_at[c]
                if tops[c]:
                    z, j, s = _model_fields(data, st, True)
                    _model_into(z, j, tops[c], s, g_scratch, p_scratch, cdfs, cdf_at[c])
                    cdf_at[c + 1] += 2 * tops[c] + 2
                    _slots(cdfs, cdf_at[c], 2 * tops[c] + 1, tabs, c << SLOT_BITS)
            w = st[WORD]
            state = np.uint64(st[STATE])
            for ell in range(bounds.size - 1):
                counts[:] = 0
                for t in range(bounds[ell], bounds[ell + 1]):
                    x0, x1, x2 = rv[par[t, 0]], rv[par[t, 1]], rv[par[t, 2]]
                    total = x0 + x1 + x2
                    mag = max(abs(x0), max(abs(x1), abs(x2)))
                    if ptr[t + 1] - ptr[t] > PARENT_WIDTH:
                        for j in range(ptr[t] + PARENT_WIDTH, ptr[t + 1]):
                            x = rv[at[parents[j]]]
                            total += x
                            mag = max(mag, abs(x))
                    c = lut[min(act[t] + 2 * mag, last)]
                    sign[t] = -1 if total < 0 else 1
                    members[c, counts[c]] = t
                    counts[c] += 1
                    rv[t] = 0
                for c in range(n_classes):
                    tc = tops[c]
                    if tc == 0:
                        continue  # an all-zero class: no symbols
                    c0, t0 = cdf_at[c], c << SLOT_BITS
                    # Value 0 (symbol tc) is tested first: on that predicted branch the state
                    # update waits on no table load; _pop's steps otherwise, the same integers.
                    lo = np.uint64(cdfs[c0 + tc])
                    freq = np.uint64(cdfs[c0 + tc + 1]) - lo
                    for m in range(counts[c]):
                        t = members[c, m]
                        q = state & _MASK
                        if q - lo < freq:  # unsigned: false below lo too
                            state = (state >> np.uint64(PRECISION)) * freq + (q - lo)
                            if state < _LOW and w > 0:
                                w -= 1
                                state = (state << np.uint64(32)) | np.uint64(words[w])
                        else:
                            sym, w, state = _pop(words, w, state, cdfs, c0, tabs, t0)
                            rv[t] = sign[t] * (sym - tc)
            st[WORD] = w
            st[STATE] = np.int64(state)
            row[:] = rv[:v]
        for t in range(v):
            act[t] = (act[t] >> 1) + abs(row[t])
    for t in range(v):
        activity[order[t]] = act[t]
