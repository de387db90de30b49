"""Index models for order-preserving FACES (issue 18): the ideal cost of each, per clip.

Codec 2 (spec §6.6) codes a mesh as a gate traversal: connectivity symbols (is there a face
across the gate, is its apex new, which reached vertex) plus, for every new vertex, its index in
the caller's numbering. This script replays codec 2's traversal (visiting orders 0 and 1,
exactly as `_connectivity_kernel.encode_faces` runs it; checked against the kernel's symbol
counts and, for the codec's own model, its index symbols) and measures, before anything is
built, what each candidate model of the new-vertex index would cost: the ideal of a model is the
empirical entropy of each of its symbol streams (one static distribution per stream, no header:
a lower bound on any coder of those streams, Gibbs' inequality), integers coded as their signed
bit length (a symbol) plus the bits below the leading one (raw); the adaptive column codes the
same symbols with count-updated models (frequency + 1 escape, unseen symbols 1/64 of it, no
header), which a coder could reach. The connectivity part is the same for every model (the
kernel's FACE/NEW/KNOWN/OTHER and seed-flag symbols at the best context cap), so a model can
only bring the clip under the target when connectivity + index ≤ the target.

Models of the index c of a new vertex across gate u → v (w the third corner of the gate's
triangle, `last` the last new index; ranks count the vertices not reached yet):
  codec 2         the six guesses of §6.6 (last + 1, max + 1, u + v − w, min + 1, max − 1,
                  min − 1), one binary stream per guess, then the rank relative to max(u, v) + 1
  unreached rank  no guesses: the rank of c among the unreached (the smallest unreached is 0)
  rank vs last    no guesses: the rank relative to last + 1 among the unreached
  guesses + last  codec 2's guesses, the escape relative to last + 1
  quad guesses    codec 2's guesses then w ± 1..3, max + 2..3, min − 2..3, last + 2..3 (the
                  corners of a quad split into two triangles are four consecutive indices in a
                  first-use numbering of a quad list)
  quad window     the unreached within ± 4 of last + 1, u, v, w and the three latest neighbours
                  of u and of v, ordered by distance (ties: that reference order); c's position
                  in one symbol whose stream is the window's size (≤ 12), else escape vs max + 1
  adaptive ctx    codec 2's guesses, each guess bit in a count-updated context (guess, the
                  previous new vertex's outcome: which guess hit or escape)
  chosen ref      codec 2's guesses; the escape relative to the nearest (by rank) of max + 1,
                  last + 1, w, min(u, v), the encoder's choice coded as a symbol
  components      codec 2's model with every component's seed triangle free (its first corners
                  and its place in the numbering given) — a lower bound for any use of the
                  component structure (chickenCrossing: 41 components, contiguous index blocks)
  comp + rank     as components, the escape as the rank among the unreached of c's component
                  (its smallest unreached is 0)
  oracle          not buildable, a lower bound for reference-based models: the rank distance to
                  the nearest of last + 1, u, v, w and every reached neighbour of u and v,
                  the choice of reference free

Codec 4 (the vertex sweep, §6.6.1) has no separate index: its row splits the ideal of its own
streams into vertex counts, fan starts, fan turns and escapes (index differences, mantissas
raw); "sweep, free esc" is its ideal with every escape free, a lower bound for any escape model.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/faces_models.py [--data DIR]
        [--clips horse-gallop,chickenCrossing] [--out benchmarks/results/faces_models.txt]

benchmarks/results/faces_models_all.txt: the same with --clips horse-gallop,chickenCrossing,
pcow,pdance (the two clips that meet the target with codec 4, for comparison).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import sys
import time
from collections import Counter, defaultdict

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path[:0] = [
    str(pathlib.Path(__file__).parents[1]),
    str(pathlib.Path(__file__).parents[1] / "codec"),
]

import numba  # noqa: E402
import numpy as np  # noqa: E402

from apca import _connectivity_kernel as K  # noqa: E402
from apca import _sweep_kernel as SK  # noqa: E402
from apca._connectivity import narrow_streams  # noqa: E402
from apca._connectivity_kernel import (  # noqa: E402
    _add_edge,
    _context,
    _new_state,
    _pop,
)

SEED_NEW, SEED_KNOWN, GATE_NEW, GATE_KNOWN, GATE_OPEN = range(5)


@numba.njit(cache=True)
def trace(faces, n_vertices, order):
    """codec 2's traversal (the loop of `_connectivity_kernel.encode_faces`, no symbols): rows
    (kind, u, v, w, c, last) in decoding order, kind one of SEED_NEW .. GATE_OPEN."""
    T = faces.shape[0]
    V = n_vertices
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
    st = _new_state(T, V, order)
    gsrc, gdst, gopp, galive = st[0], st[1], st[2], st[3]
    counts = st[9]
    rec = np.zeros((7 * T + 16, 7), np.int64)
    n = 0
    last = -1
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
                rec[n, 0] = SEED_KNOWN if seen[c] else SEED_NEW
                rec[n, 4], rec[n, 5] = c, last
                n += 1
                if not seen[c]:
                    seen[c] = True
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
        found = -1
        for i in range(ptr[v], ptr[v + 1]):
            if target[i] == u and not used[owner[i]]:
                found = i
                break
        rec[n, 1], rec[n, 2], rec[n, 3], rec[n, 6] = u, v, w, _context(nf, u, v)
        if found < 0:
            rec[n, 0] = GATE_OPEN
            n += 1
            continue
        used[owner[found]] = True
        done += 1
        c = third[found]
        rec[n, 0] = GATE_KNOWN if seen[c] else GATE_NEW
        rec[n, 4], rec[n, 5] = c, last
        n += 1
        if not seen[c]:
            seen[c] = True
            last = c
        nf[u] += 1
        nf[v] += 1
        nf[c] += 1
        _add_edge(c, v, u, st)
        _add_edge(u, c, v, st)
    return rec[:n, :6]


class Fenwick:
    """Counts of the unreached vertices (Fenwick 1994)."""

    def __init__(self, n: int):
        self.n, self.t = n, [0] * (n + 1)
        for i in range(1, n + 1):
            self.t[i] += 1
            j = i + (i & -i)
            if j <= n:
                self.t[j] += self.t[i]

    def take(self, i: int) -> None:
        i += 1
        while i <= self.n:
            self.t[i] -= 1
            i += i & -i

    def below(self, i: int) -> int:
        """Unreached vertices with index < i."""
        i, s = max(0, min(i, self.n)), 0
        while i > 0:
            s += self.t[i]
            i -= i & -i
        return s


class Streams:
    """Symbols by stream: the ideal (static empirical entropy) and adaptive code lengths."""

    def __init__(self):
        self.streams = defaultdict(list)
        self.raw = 0.0
        self.tables = defaultdict(Counter)
        self.adaptive = 0.0

    def sym(self, stream, x) -> None:
        self.streams[stream].append(x)
        table = self.tables[stream]
        total = sum(table.values()) + 1
        p = table[x] / total if table[x] else 1 / total / 64
        self.adaptive -= np.log2(p)
        table[x] += 1

    def int(self, stream, r: int) -> None:
        e = abs(r).bit_length()
        self.sym(stream, e if r >= 0 else -e)
        self.raw += max(e - 1, 0)
        self.adaptive += max(e - 1, 0)

    def ideal(self) -> float:
        bits = self.raw
        for values in self.streams.values():
            c = np.array(list(Counter(values).values()), float)
            bits -= float((c * np.log2(c / c.sum())).sum())
        return bits


def guesses(u, v, w, last, n_vertices, seen, extra=()):
    """(slot, vertex) of codec 2's candidate slots (`_connectivity_kernel._candidates`) then
    `extra`, reached, out-of-range and repeated ones dropped; a hit is coded as a miss on each
    slot before it (slot's own stream) and a hit on its own."""
    hi, lo = max(u, v), min(u, v)
    out, taken = [], set()
    for slot, c in enumerate((last + 1, hi + 1, u + v - w, lo + 1, hi - 1, lo - 1, *extra)):
        if 0 <= c < n_vertices and not seen[c] and c not in taken:
            out.append((slot, c))
        taken.add(c)
    return out


def _code_guesses(streams: Streams, cands, c: int, tag=()) -> bool:
    """The guess bits of vertex c into `streams` (context `tag` + slot, slots ≥ 6 merged);
    whether a guess hit."""
    for slot, g in cands:
        streams.sym(("slot", min(slot, 6), *tag), 0 if g == c else 1)
        if g == c:
            return True
    return False


MODELS = (
    "codec 2",
    "unreached rank",
    "rank vs last",
    "guesses + last",
    "quad guesses",
    "quad window",
    "adaptive ctx",
    "chosen ref",
    "components",
    "comp + rank",
    "oracle",
)


def components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Component label per vertex (edge-connected through triangles; -1 unreferenced)."""
    parent = np.arange(n_vertices)

    def root(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b, c in faces.tolist():
        for p, q in ((a, b), (b, c)):
            rp, rq = root(p), root(q)
            if rp != rq:
                parent[max(rp, rq)] = min(rp, rq)
    label = np.array([root(x) for x in range(n_vertices)])
    used = np.zeros(n_vertices, bool)
    used[faces.ravel()] = True
    return np.where(used, label, -1)


def measure_index(rec: np.ndarray, faces: np.ndarray, n_vertices: int) -> dict:
    """{model: Streams} of the new-vertex indices of one traversal."""
    V = n_vertices
    comp = components(faces, V)
    members = defaultdict(list)
    for x in np.flatnonzero(comp >= 0):
        members[int(comp[x])].append(int(x))
    block = {k: (min(m), max(m) + 1) for k, m in members.items()}
    seen = np.zeros(V, bool)
    fen = Fenwick(V)
    neighbours = defaultdict(list)
    out = {m: Streams() for m in MODELS}
    previous = "start"
    for kind, u, v, w, c, last in rec.tolist():
        if kind in (SEED_KNOWN, GATE_OPEN):
            continue
        if kind == GATE_KNOWN:
            for a, b in ((u, v), (v, c), (c, u)):
                neighbours[a].append(b)
                neighbours[b].append(a)
            continue
        rank = fen.below(c)
        if kind == SEED_NEW:
            r = rank - fen.below(last + 1)
            for m in MODELS[:8]:
                out[m].int("rank", r)
            out["oracle"].int("rank", r)
        else:
            hi, lo = max(u, v), min(u, v)
            vs_hi = rank - fen.below(hi + 1)
            vs_last = rank - fen.below(last + 1)
            base = guesses(u, v, w, last, V, seen)
            hit = any(g == c for _, g in base)
            for m in ("codec 2", "guesses + last", "chosen ref", "components", "comp + rank"):
                _code_guesses(out[m], base, c)
            _code_guesses(out["adaptive ctx"], base, c, (previous,))
            previous = next((s for s, g in base if g == c), "escape")
            if not hit:
                out["codec 2"].int("rank", vs_hi)
                out["adaptive ctx"].int("rank", vs_hi)
                out["guesses + last"].int("rank", vs_last)
                out["components"].int("rank", vs_hi)
                lo_block = block[int(comp[c])][0]
                out["comp + rank"].int("rank", rank - fen.below(lo_block))
                refs = [hi + 1, last + 1, w, lo]
                dist = [rank - fen.below(x) for x in refs]
                pick = min(range(4), key=lambda i: abs(dist[i]))
                out["chosen ref"].sym("ref", pick)
                out["chosen ref"].int("rank", dist[pick])
            out["unreached rank"].int("rank", rank)
            out["rank vs last"].int("rank", vs_last)
            extra = [w + 1, w - 1, hi + 2, lo - 2, w + 2, w - 2, w + 3, w - 3, hi + 3, lo - 3]
            quad = guesses(u, v, w, last, V, seen, (*extra, last + 2, last + 3))
            if not _code_guesses(out["quad guesses"], quad, c):
                out["quad guesses"].int("rank", vs_hi)
            refs = [last + 1, u, v, w, *neighbours[u][-3:], *neighbours[v][-3:]]
            score = {}
            for j, x in enumerate(refs):
                for d in range(-4, 5):
                    t = x + d
                    if 0 <= t < V and not seen[t]:
                        key = (abs(d), j, d)
                        if t not in score or key < score[t]:
                            score[t] = key
            window = sorted(score, key=score.__getitem__)
            size = min(len(window), 12)
            out["quad window"].sym(("window", size), window.index(c) if c in score else "esc")
            if c not in score:
                out["quad window"].int("rank", vs_hi)
            refs = {last + 1, u, v, w, *neighbours[u], *neighbours[v]}
            out["oracle"].int("rank", min((rank - fen.below(x) for x in refs), key=abs))
            for a, b in ((u, v), (v, c), (c, u)):
                neighbours[a].append(b)
                neighbours[b].append(a)
        seen[c] = True
        fen.take(c)
    return out


def _entropy(stream: np.ndarray, val: np.ndarray) -> float:
    if not len(stream):
        return 0.0
    pairs = stream.astype(np.int64) * 128 + np.clip(val + 64, 0, 127)
    joint = np.bincount(pairs)
    per_stream = np.bincount(np.arange(joint.size) // 128, weights=joint)
    p = joint[joint > 0]
    n = per_stream[np.arange(joint.size)[joint > 0] // 128]
    return float(-(p * np.log2(p / n)).sum())


def _ints_ideal(sid, val, narrow, streams) -> float:
    """Ideal of the integer streams `streams` (symbols) plus their raw mantissa bits."""
    m = np.isin(sid, streams)
    return _entropy(narrow[m], val[m]) + float(np.maximum(np.abs(val[m]) - 1, 0).sum())


def measure_kernel(faces: np.ndarray, n_vertices: int, order: int) -> dict:
    """From the codec 2 kernel's own symbols: the connectivity's ideal (best context cap) and
    the index's (guesses + rank, raw mantissas), and the counts that check `trace`."""
    sid, val, _ = K.encode_faces(faces, n_vertices, False, order)
    conn_streams = np.r_[np.arange(K.S_OTHER), K.S_SEED]
    best = np.inf
    for cap in range(K.MAX_CAP + 1):
        narrow = narrow_streams(cap, K)[sid]
        m = np.isin(sid, conn_streams)
        bits = _entropy(narrow[m], val[m]) + _ints_ideal(
            sid, val, narrow, [K.S_OTHER, K.S_SEED_KNOWN]
        )
        best = min(best, bits)
    slot = (sid >= K.S_SLOT) & (sid < K.S_RANK)
    index = _entropy(sid[slot], val[slot]) + _ints_ideal(sid, val, sid, [K.S_RANK])
    checks = dict(
        open=int(np.count_nonzero((sid < K.S_NEW) & (val == 1))),
        new=int(np.count_nonzero((sid >= K.S_NEW) & (sid < K.S_KNOWN) & (val == 0))),
        seed=int(np.count_nonzero(sid == K.S_SEED)),
    )
    return dict(conn=best, index=index, checks=checks)


def measure_sweep(faces: np.ndarray, n_vertices: int) -> dict:
    """The ideal of codec 4's streams, split by role (mantissas with the escapes)."""
    sid, val = SK.encode_faces(faces, n_vertices)
    parts = dict(
        count=(sid < SK.S_BD),
        start=(sid >= SK.S_BD) & (sid <= SK.S_FAR),
        turn=(sid >= SK.S_MORE) & (sid <= SK.S_CSEL),
    )
    out = {k: _entropy(sid[m], val[m]) for k, m in parts.items()}
    out["escape"] = _ints_ideal(sid, val, sid, [SK.S_A, SK.S_B, SK.S_C])
    return out


def measure(name: str, faces: np.ndarray) -> tuple[list[str], dict]:
    f = np.ascontiguousarray(faces, dtype=np.int64)
    V = int(f.max()) + 1
    lines, best = [], {}
    for order in (0, 1):
        t0 = time.perf_counter()
        rec = trace(f, V, order)
        kern = measure_kernel(f, V, order)
        kinds = np.bincount(rec[:, 0], minlength=5)
        got = dict(
            open=int(kinds[GATE_OPEN]),
            new=int(kinds[GATE_NEW]),
            seed=int(kinds[SEED_NEW] + kinds[SEED_KNOWN]),
        )
        if got != kern["checks"]:
            raise SystemExit(f"{name}: trace {got} differs from the kernel {kern['checks']}")
        models = measure_index(rec, f, V)
        if abs(models["codec 2"].ideal() - kern["index"]) > 1e-6 * V:
            raise SystemExit(
                f"{name}: codec 2 model {models['codec 2'].ideal():.1f} bits, "
                f"kernel {kern['index']:.1f}"
            )
        conn = kern["conn"] / V
        lines.append(
            f"{name:16s} {order:5d} check: trace = kernel ({got['open']} open gates, "
            f"{got['new']} new apexes, {got['seed']} seed corners); codec 2 model = kernel's "
            f"index symbols ({kern['index'] / V:.4f} bits per vertex)"
        )
        for m in MODELS:
            idx, ada = models[m].ideal() / V, models[m].adaptive / V
            lines.append(
                f"{name:16s} {order:5d} {m:15s} {conn:6.2f} {idx:6.2f} {ada:6.2f} {conn + idx:6.2f}"
            )
            best[m] = min(best.get(m, np.inf), conn + idx)
        lines[-1] += f"   ({time.perf_counter() - t0:.1f} s)"
    sw = measure_sweep(f, V)
    lines.append(
        f"{name:16s} sweep codec 4: counts {sw['count'] / V:.2f} + fan starts "
        f"{sw['start'] / V:.2f} + fan turns {sw['turn'] / V:.2f} + escapes "
        f"{sw['escape'] / V:.2f} = {sum(sw.values()) / V:.2f}"
    )
    best["sweep"] = sum(sw.values()) / V
    best["sweep, free esc"] = (sw["count"] + sw["start"] + sw["turn"]) / V
    return lines, best


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    default = pathlib.Path(__file__).parents[1] / ".." / "shared" / "data" / "anim"
    ap.add_argument("--data", default=str(os.environ.get("JAXSIMP_DATA_ANIM", default)))
    ap.add_argument(
        "--clips",
        default="horse-gallop,chickenCrossing",
        help="comma-separated clip names in --data (horse-gallop,chickenCrossing)",
    )
    ap.add_argument("--target", type=float, default=6.0, help="bits per vertex (6.0)")
    ap.add_argument("--out", default=None, help="also write the tables to this file")
    args = ap.parse_args()
    names = args.clips.split(",")
    lines = [
        "ideal bits per vertex of the kept numbering: connectivity (codec 2's symbols, best cap)"
        " + new-vertex index (model); adaptive: the index with count-updated models",
        f"{'clip':16s} {'order':>5s} {'index model':15s} {'conn':>6s} {'index':>6s} "
        f"{'adapt':>6s} {'total':>6s}",
    ]
    summary = {}
    for name in names:
        faces = np.load(pathlib.Path(args.data) / f"{name}.npz")["faces"]
        rows, best = measure(name, faces)
        lines += rows
        summary[name] = best
    lines += [
        "",
        f"best total per model over both visiting orders (ideal bits per vertex; target ≤ "
        f"{args.target:g})",
        f"{'model':15s} " + " ".join(f"{n:>16s}" for n in names) + "  reaches target on all",
    ]
    for m in (*MODELS, "sweep", "sweep, free esc"):
        vals = [summary[n][m] for n in names]
        ok = "yes" if all(x <= args.target for x in vals) else "no"
        lines.append(f"{m:15s} " + " ".join(f"{x:16.2f}" for x in vals) + f"  {ok}")
    text = "\n".join(lines)
    print(text)
    if args.out:
        pathlib.Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
