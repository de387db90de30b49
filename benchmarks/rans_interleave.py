"""Would interleaved rANS states decode faster here? (issue 15: a candidate decode-friendly layout)

    OPENBLAS_NUM_THREADS=1 python benchmarks/rans_interleave.py [--symbols 548000] [--repeat 21]
        [--out benchmarks/results/rans_interleave.txt]

One symbol stream shaped like horse-gallop's BASES residuals (88 % zeros, the rest in
[−2, 2]; one codec-3 model, the format's 24-bit quantisation and slot table) is coded with
K = 1, 2 or 4 rANS states (symbol m by state m mod K, one shared word stream: the encoder runs
backwards, the decoder pops round-robin with the format's `_pop`), then decoded; best of
--repeat CPU times. If the decode were bound by the latency of one state's update chain, K > 1
would be faster.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numba
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "codec")]

from apca import _rans  # noqa: E402
from apca._rans_kernel import PRECISION, _pop, _slots  # noqa: E402


@numba.njit(cache=True)
def encode(sym, cdf, n_states, words):
    state = np.zeros(n_states, np.uint64)
    n = 0
    for m in range(sym.size - 1, -1, -1):
        k = m % n_states
        left = np.uint64(cdf[sym[m]])
        freq = np.uint64(cdf[sym[m] + 1]) - left
        s = state[k]
        if (s >> np.uint64(64 - PRECISION)) >= freq:
            words[n] = np.uint32(s & np.uint64(0xFFFFFFFF))
            n += 1
            s >>= np.uint64(32)
        state[k] = ((s // freq) << np.uint64(PRECISION)) | (left + s % freq)
    return state, n


@numba.njit(cache=True)
def decode(words, n, state, cdf, n_states, out):
    tabs = np.empty(256, np.int64)
    _slots(cdf, 0, cdf.size - 1, tabs, 0)
    w = n
    s0 = state[0]
    s1 = state[min(1, n_states - 1)]
    s2 = state[min(2, n_states - 1)]
    s3 = state[min(3, n_states - 1)]
    if n_states == 1:
        for m in range(out.size):
            out[m], w, s0 = _pop(words, w, s0, cdf, 0, tabs, 0)
    elif n_states == 2:
        for m in range(0, out.size, 2):
            out[m], w, s0 = _pop(words, w, s0, cdf, 0, tabs, 0)
            out[m + 1], w, s1 = _pop(words, w, s1, cdf, 0, tabs, 0)
    else:
        for m in range(0, out.size, 4):
            out[m], w, s0 = _pop(words, w, s0, cdf, 0, tabs, 0)
            out[m + 1], w, s1 = _pop(words, w, s1, cdf, 0, tabs, 0)
            out[m + 2], w, s2 = _pop(words, w, s2, cdf, 0, tabs, 0)
            out[m + 3], w, s3 = _pop(words, w, s3, cdf, 0, tabs, 0)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--symbols", type=int, default=548000, help="a multiple of 4")
    parser.add_argument("--repeat", type=int, default=21)
    parser.add_argument(
        "--out", default=str(ROOT / "benchmarks" / "results" / "rans_interleave.txt")
    )
    args = parser.parse_args()
    n = args.symbols // 4 * 4
    rng = np.random.default_rng(15)
    values = np.where(rng.random(n) < 0.88, 0, rng.integers(-2, 3, n))
    top = 2
    cdf = _rans._model(int(0.88 * 4096), 20, top, 32)
    sym = (values + top).astype(np.int64)
    lines = [
        f"rans_interleave: {n} symbols (88 % zeros), best of {args.repeat} CPU times; machine "
        "shared with other jobs (2 cores)",
        "",
        f"{'states':>6} {'words':>7} {'decode ms':>9} {'ns/symbol':>9} exact",
    ]
    for n_states in (1, 2, 4):
        words = np.empty(n + 8, np.uint32)
        state, n_words = encode(sym, cdf, n_states, words)
        out = np.empty(n, np.int64)
        decode(words, n_words, state, cdf, n_states, out)
        exact = np.array_equal(out, sym)
        best = float("inf")
        for _ in range(args.repeat):
            t0 = time.process_time()
            decode(words, n_words, state, cdf, n_states, out)
            best = min(best, time.process_time() - t0)
        lines.append(
            f"{n_states:>6} {n_words:>7} {best * 1e3:>9.2f} {best / n * 1e9:>9.2f} "
            f"{'yes' if exact else 'NO'}"
        )
        print(lines[-1], flush=True)
    pathlib.Path(args.out).write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
