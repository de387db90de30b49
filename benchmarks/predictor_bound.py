"""How much a stronger spatial predictor of the basis rows could save: an upper bound (issue 13).

For each clip and KG target, encodes with the default encoder (`apca.encode`, codec 3), reads the
quantised basis codes back by the decoder's own steps (`apca._decode.ans_codes`,
`_payloads.unpack_bases`) and measures the empirical entropy of the rows' residuals under:

- today's predictor (spec §6.4: π1 = rounded mean of the parents, extrapolation by w/4 quarters
  of π1 − π2, the row's own w);
- (a/row) fitted weights on [π1, π2], one set per row (a side-info of a few bytes per row);
- (b/row) the same on [π1, π2, s], s = the mean of the row's codes at the already-decoded
  same-level mesh neighbours (those before the vertex in level order: causal, a decoder
  reconstructs a level's codes in level order once the level's residuals are read) minus π1,
  0 where there is none;
- (c/row) the same on [π1, π2, s, p], p = the previous row's co-located residual (today's
  predictor, same axis; 0 for row 0);
- (a), (b), (c): the same features with one set of weights per row and mesh level.

Weights are multiples of 1/16 (as a format would store them), the prediction rounded
(⌊x + 1/2⌋); each set is fitted by IRLS towards
the least absolute residual from today's weights, keeping the best of the start and four rounds
by a bits proxy (`_cost`). A decoder simulation of (b/row) on one horse-gallop row reproduced
the codes exactly (the features are causal).

Every stronger predictor is fitted with hindsight on the very codes it predicts and its weights
are not charged (their count is printed: negligible per row, not per level): the figures are
upper bounds on their gain. The entropy is the empirical (hindsight) histogram entropy of the
codec-3 symbols σ·r per row and per codec-3 context class (§6.5: activity + 2·max |parent
residual|, sign of the parents' sum), the classes recomputed from each predictor's own
residuals (also for a file the encoder wrote in codec 2, which it does where that is smaller);
"real" is the BASES chunk as written, "coded" the same codes re-coded by the encoder's own
codec-3 row writer (`coded_bytes`: equal to real for a codec-3 file), and each variant's B/tod
is its residuals' coded BASES bytes over today's. The implied saving applies B/tod to the real
BASES bytes, as a percentage of the whole file (weights not charged), next to what the 10 %
target still needs (geometric mean over the four clips, from
benchmarks/results/ratebases.txt: -3.94 % at KG 0.5, -7.48 % at KG 0.1).

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=.:codec python benchmarks/predictor_bound.py \\
        [--data DIR] [--kg 0.5 0.1] [--clips pcow horse-gallop]
"""

import argparse
import os
import pathlib
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
sys.path[:0] = [
    str(pathlib.Path(__file__).parents[1]),
    str(pathlib.Path(__file__).parents[1] / "codec"),
]

import numpy as np  # noqa: E402
import scipy.sparse as sp  # noqa: E402

import apca  # noqa: E402
from apca import _contexts, _decode, _payloads  # noqa: E402
from apca._rans import BlockWriter  # noqa: E402

EDGES = np.array([1, 2, 4, 7, 11, 17, 28])  # codec-3 context classes (spec §6.5)
NEED = {0.5: 0.90 / 0.9369 - 1, 0.1: 0.90 / 0.9728 - 1}  # ratebases.txt, new/issue geomeans
VARIANTS = ("today", "a/row", "b/row", "c/row", "a", "b", "c")


class Mesh:
    """Level-order views of the mesh: parents, same-level earlier neighbours, levels."""

    def __init__(self, levels, faces, V):
        self.order, b = levels.order, levels.bounds
        self.V = V
        self.level = np.repeat(np.arange(b.size - 1), np.diff(b))  # by level-order position
        # parents: rows are level-order positions, columns vertex indices
        self.P = sp.csr_matrix((np.ones(levels.index.size), levels.index, levels.ptr), shape=(V, V))
        self.n = np.diff(levels.ptr)
        f = np.asarray(faces, np.int64)
        i = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
        j = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
        pos = np.empty(V, np.int64)
        pos[self.order] = np.arange(V)
        pi, pj = pos[i], pos[j]
        keep = (pi != pj) & (self.level[pi] == self.level[pj]) & (pj < pi)
        a = sp.csr_matrix((np.ones(keep.sum()), (pi[keep], pj[keep])), shape=(V, V))
        a.data[:] = 1.0  # repeated edges count once
        self.S = a  # level-order rows and columns
        self.ns = np.asarray(a.sum(1)).ravel()
        self.groups = [np.flatnonzero(self.level == ell) for ell in range(1, b.size - 1)]

    def rmean(self, s):
        """⌊(2S + n) / (2n)⌋ on integer sums (n ≥ 1)."""
        return (2 * s + self.n) // (2 * np.maximum(self.n, 1))

    def pis(self, q):
        """π1, π2 [V] in level order of the integer field q [V] by vertex."""
        pi1 = np.where(self.n > 0, self.rmean(np.rint(self.P @ q).astype(np.int64)), q[self.order])
        pi1v = np.empty(self.V, np.int64)
        pi1v[self.order] = pi1
        pi2 = np.where(self.n > 0, self.rmean(np.rint(self.P @ pi1v).astype(np.int64)), pi1)
        return pi1, pi2

    def symbols(self, r_rows):
        """Codec-3 (class, σ·r) [k, V] of residual rows [k, V] in level order (one axis)."""
        act = np.zeros(self.V, np.int64)
        cls, sym = [], []
        for r in r_rows:
            rv = np.empty(self.V, np.int64)
            rv[self.order] = r
            mabs = self.P.multiply(np.abs(rv)[None, :]).tocsr().max(axis=1).toarray().ravel()
            ssum = np.rint(self.P @ rv)
            t = act + 2 * np.rint(mabs).astype(np.int64)
            cls.append(np.searchsorted(EDGES, t, side="right"))
            sym.append(np.where(ssum < 0, -r, r))
            act = (act >> 1) + np.abs(r)
        return cls, sym


def entropy_bits(cls, sym) -> float:
    """Hindsight histogram entropy in bits of symbols per row and class."""
    total = 0.0
    for c, s in zip(cls, sym):
        for k in np.unique(c):
            _, counts = np.unique(s[c == k], return_counts=True)
            p = counts / counts.sum()
            total -= float(counts @ np.log2(p))
    return total


def _cost(r) -> float:
    """Bits proxy of integer residuals under a two-sided geometric code: most of these rows are
    mostly zeros, so the count of nonzeros matters as much as their size."""
    a = np.abs(r)
    return float(np.sum((a > 0) * (2 + 2 * np.log2(1 + a))))


def fit_rows(q_rows, feats, groups, w_rows):
    """Residuals q − round(X θ), θ per group of level-order positions: IRLS towards the least
    absolute residual from today's weights (1 + w/4, −w/4, 0, …), 4 rounds, keeping whichever
    of the start and the rounds has the lowest `_cost` (so never worse than today by it)."""
    out = q_rows.copy()
    for i, (q, x, w) in enumerate(zip(q_rows, feats, w_rows)):
        start = np.zeros(x.shape[1])
        start[:2] = 1 + w / 4, -w / 4
        for g in groups:
            xg, qg = x[g], q[g].astype(np.float64)
            theta, best, cost = start, None, np.inf
            for _ in range(5):
                theta = np.round(theta * 16) / 16  # weights in sixteenths, as a format would
                r = q[g] - np.floor(xg @ theta + 0.5).astype(np.int64)
                if (c := _cost(r)) < cost:
                    best, cost = r, c
                wt = 1 / np.sqrt(np.maximum(np.abs(qg - xg @ theta), 0.5))
                theta, *_ = np.linalg.lstsq(xg * wt[:, None], qg * wt, rcond=None)
            out[i, g] = best
    return out


def coded_bytes(rows_by_axis, e_sigma, w_rows, levels) -> int:
    """Bytes of BASES with these residual rows coded as codec-3 context rows (the encoder's own
    writer, as `_payloads.context_bases` does): the real size a predictor's residuals would
    take, weights (side-info) not counted."""
    writer, table = BlockWriter(skew=True), _contexts.parent_table(levels)
    for rows, e, wr in zip(rows_by_axis, e_sigma, w_rows):
        writer.block(e)
        writer.block(np.asarray(wr, np.int64))
        activity = np.zeros(levels.order.size, np.int64)
        for row in rows:
            _contexts.write_row(writer, row, activity, levels, table)
            activity[levels.order] = (activity[levels.order] >> 1) + np.abs(row)
    return len(writer.finish())


def measure(data: bytes, faces):
    head, payloads, levels, parts = _decode.ans_codes(data)
    q_mean = parts[0]
    payload, at = payloads["BASES"]
    q_bases, e_sigma, w_rows = _payloads.unpack_bases(
        payload, at, ks=head["k"], q_mean=q_mean, levels=levels, skew=head["entropy"] == 3
    )
    mesh = Mesh(levels, faces, head["V"])
    tail = np.flatnonzero(mesh.n > 0)
    bits = dict.fromkeys(VARIANTS, 0.0)
    params = dict.fromkeys(VARIANTS, 0)
    rows = {v: [] for v in VARIANTS}
    for qb, wr in zip(q_bases, w_rows):
        if not len(qb):
            for v in VARIANTS:
                rows[v].append(qb)
            continue
        today = _payloads.basis_residuals(qb, q_mean, levels, wr)
        q_lo = qb[:, mesh.order]
        fa, fb, fc = [], [], []
        for i, q in enumerate(qb):
            p1, p2 = mesh.pis(q)
            same = np.where(mesh.ns > 0, (mesh.S @ q_lo[i]) / np.maximum(mesh.ns, 1) - p1, 0.0)
            prev = today[i - 1] if i else np.zeros(mesh.V)
            fa.append(np.stack([p1, p2], 1).astype(np.float64))
            fb.append(np.stack([p1, p2, same], 1).astype(np.float64))
            fc.append(np.stack([p1, p2, same, prev], 1).astype(np.float64))
        res = {"today": today}
        for v, f in zip("abc", (fa, fb, fc)):
            res[v + "/row"] = fit_rows(q_lo, f, [tail], wr)
            res[v] = fit_rows(q_lo, f, mesh.groups, wr)
        nl, k = len(mesh.groups), len(qb)
        for j, v in enumerate("abc"):
            params[v + "/row"] += (2 + j) * k
            params[v] += (2 + j) * k * nl
        for name, r in res.items():
            bits[name] += entropy_bits(*mesh.symbols(r))
            rows[name].append(r)
    coded = {v: coded_bytes(rows[v], e_sigma, w_rows, levels) for v in VARIANTS}
    return len(payload), bits, coded, params, len(mesh.groups), head["entropy"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default="/work/shared/data/anim")
    ap.add_argument("--kg", type=float, nargs="+", default=[0.5, 0.1])
    ap.add_argument("--clips", nargs="+", default=["pcow", "horse-gallop"])
    args = ap.parse_args()
    print(
        f"{'clip':15s} {'KG':>4s} {'file B':>7s} {'BASES B':>7s} {'coded':>7s} {'H today':>7s} "
        f"{'real/H':>6s} | "
        + " | ".join(f"{v:>5s}: H/tod  B/tod file %" for v in VARIANTS[1:])
        + " | codec, levels, weights a/row/a/b/c"
    )
    saved = {kg: {v: [] for v in VARIANTS[1:]} for kg in args.kg}
    for name in args.clips:
        z = np.load(pathlib.Path(args.data) / f"{name}.npz")
        x, faces = z["vertices"], z["faces"]
        for kg in args.kg:
            data = apca.encode(x, faces=faces, kg=kg)
            real, bits, coded, params, nl, codec = measure(data, faces)
            h0 = bits["today"] / 8
            cells = []
            for v in VARIANTS[1:]:
                ratio = bits[v] / bits["today"]
                cr = coded[v] / coded["today"]
                pct = 100 * real * (cr - 1) / len(data)
                saved[kg][v].append(pct)
                cells.append(f"{ratio:13.4f} {cr:6.4f} {pct:+6.2f}")
            print(
                f"{name:15s} {kg:4.2f} {len(data):7d} {real:7d} {coded['today']:7d} {h0:7.0f} "
                f"{real / h0:6.3f} | "
                + " | ".join(cells)
                + f" | {codec}, {nl}, {params['a/row']}/{params['a']}/{params['b']}/{params['c']}"
            )
    for kg in args.kg:
        means = ", ".join(f"{v} {np.mean(saved[kg][v]):+.2f} %" for v in VARIANTS[1:])
        print(
            f"KG {kg}: mean whole-file saving over these clips: {means}; "
            f"the 10 % target needs {100 * NEED.get(kg, float('nan')):+.2f} % more"
        )


if __name__ == "__main__":
    main()
