"""The compiled rANS coder (`_rans_kernel`) against constriction 0.5, its test oracle, and
against the pseudo-code of spec/apca.md §6.3: the same words, symbols and errors."""

import json
import math
import pathlib
from fractions import Fraction

import constriction
import numpy as np
import pytest

import apca
from apca import _decode, _payloads, _rans
from apca import _rans_kernel as kernel

ROOT = pathlib.Path(__file__).parents[1]
VECTORS = ROOT / "spec" / "vectors"
DATA = ROOT.parent / "shared" / "data" / "anim"


def _oracle_words(runs) -> np.ndarray:
    """constriction's words for runs [(symbols 0..2L, z, j, L, s or None)], popped in order."""
    coder = constriction.stream.stack.AnsCoder()
    for sym, z, j, top, s in reversed(runs):
        model = constriction.stream.model.Categorical(
            _rans.probabilities(z, j, top, s), perfect=False
        )
        coder.encode_reverse(np.asarray(sym, np.int32), model)
    return coder.get_compressed().astype(np.uint32)


def _compiled_words(runs) -> np.ndarray:
    cdfs = [_rans._model(z, j, top, s) for _, z, j, top, s in runs]
    symbols = np.concatenate([np.asarray(r[0], np.int64) for r in runs])
    words = np.empty(symbols.size + 2, np.uint32)
    n = kernel.encode(
        symbols,
        np.concatenate(cdfs),
        np.cumsum([0] + [c.size for c in cdfs], dtype=np.int64),
        np.cumsum([0] + [len(r[0]) for r in runs], dtype=np.int64),
        words,
    )
    return words[:n]


def _random_runs(rng, n_runs):
    runs = []
    for _ in range(n_runs):
        top = (
            int(rng.choice([1, 2, 3, 16384, 16383]))
            if rng.random() < 0.3
            else int(rng.integers(1, 300))
        )
        z = int(rng.choice([0, 4095])) if rng.random() < 0.3 else int(rng.integers(0, 4096))
        j = int(rng.integers(0, 64))
        s = None if rng.random() < 0.4 else int(rng.choice([0, 63, int(rng.integers(0, 64))]))
        n = int(rng.integers(1, 200))
        if rng.random() < 0.3:  # uniform: the tails and the extremes 0 and 2L
            sym = rng.integers(0, 2 * top + 1, n)
        else:
            sym = np.clip(np.rint(rng.laplace(0, rng.uniform(0.1, 30), n)), -top, top) + top
        sym[: min(2, n)] = [0, 2 * top][: min(2, n)]
        runs.append((sym.astype(np.int64), z, j, top, s))
    return runs


def test_compiled_coder_equals_constriction_on_random_runs():
    rng = np.random.default_rng(15)
    for trial in range(120):
        runs = _random_runs(rng, int(rng.integers(1, 6)))
        if trial < 64:  # every decay index with both model kinds
            sym, z, _, top, s = runs[0]
            runs[0] = (sym, z, trial, top, s)
        words = _oracle_words(runs)
        np.testing.assert_array_equal(_compiled_words(runs), words)
        st = np.zeros(4, np.int64)
        kernel.start(words, st)
        for sym, z, j, top, s in runs:
            out = np.empty(len(sym), np.int64)
            kernel.decode_into(words, st, _rans._model(z, j, top, s), top, out, 0, len(sym), 1)
            np.testing.assert_array_equal(out + top, sym)
        assert st[kernel.STATE] == 0 and st[kernel.WORD] == 0


def _spec_cdf(z, j, top, s):
    """spec §6.3.1–6.3.2 read literally: exact rationals rounded once, then binary64 sums."""
    rho = _rans.RHO[j] << 16
    g = []
    for m in range(1, top + 1):
        acc, r, e = 1 << 31, rho, m - 1
        while e:
            if e & 1:
                acc = acc * r >> 32
            r, e = r * r >> 32, e >> 1
        g.append(max(1, acc))
    big_g = sum(g)
    if s is None:
        pos = neg = [float(Fraction(x * (8191 - 2 * z), 16384 * big_g)) for x in g]
    else:
        pos = [float(Fraction(x * (8191 - 2 * z) * (2 * s + 1), 1048576 * big_g)) for x in g]
        neg = [float(Fraction(x * (8191 - 2 * z) * (127 - 2 * s), 1048576 * big_g)) for x in g]
    p = neg[::-1] + [float(Fraction(2 * z + 1, 8192))] + pos
    total = 0.0
    for x in p:
        total += x
    scale = (2**24 - len(p)) / total
    cdf, a = [], 0.0
    for i, x in enumerate(p):
        cdf.append(math.trunc(a * scale) + i)
        a += x
    return cdf + [2**24]


def _spec_decode(words, models):
    """spec §6.3.3's decoder: the symbols of runs [(cdf, n)], or None if the end test fails."""
    k = len(words)
    x = 0
    for _ in range(2):
        if k > 0:
            x, k = x << 32 | int(words[k - 1]), k - 1
    out = []
    for cdf, n in models:
        for _ in range(n):
            q = x % 2**24
            s = max(i for i in range(len(cdf) - 1) if cdf[i] <= q)
            x = (x >> 24) * (cdf[s + 1] - cdf[s]) + q - cdf[s]
            if x < 2**32 and k > 0:
                k -= 1
                x = x << 32 | int(words[k])
            out.append(s)
    return out if x == 0 and k == 0 else None


@pytest.mark.parametrize(
    "z, j, top, s",
    [(0, 0, 1, None), (4095, 63, 1, 0), (2000, 20, 40, None), (7, 45, 300, 63), (3000, 1, 5, 31)],
)
def test_spec_pseudocode_gives_the_same_model_and_symbols(z, j, top, s):
    cdf = _spec_cdf(z, j, top, s)
    assert _rans._model(z, j, top, s).tolist() == cdf
    rng = np.random.default_rng(top)
    runs = [(rng.integers(0, 2 * top + 1, 60), z, j, top, s), (np.full(30, top), z, j, top, s)]
    words = _oracle_words(runs)
    assert _spec_decode(words, [(cdf, 60), (cdf, 30)]) == [int(v) for r in runs for v in r[0]]
    assert _spec_decode(words, [(cdf, 60), (cdf, 29)]) is None  # one symbol left: not exhausted


@pytest.fixture
def oracle_finish(monkeypatch):
    """Every `BlockWriter.finish` also codes its runs with constriction and asserts equal words;
    yields the list of payloads checked."""
    params = {}
    model = _rans._model

    def spy(z, j, top, s=None):
        cdf = model(z, j, top, s)
        params[id(cdf)] = (cdf, z, j, top, s)  # the cdf stays referenced: its id stays unique
        return cdf

    checked = []
    finish = _rans.BlockWriter.finish

    def checked_finish(self):
        out = finish(self)
        runs = [(v, *params[id(c)][1:]) for v, c in self.coded]
        words = _oracle_words(runs) if runs else np.zeros(0, np.uint32)
        assert out.endswith(words.astype("<u4").tobytes())
        assert len(out) == len(_rans._varint(len(self.header))) + len(self.header) + 4 * words.size
        checked.append(out)
        return out

    monkeypatch.setattr(_rans, "_model", spy)
    monkeypatch.setattr(_rans.BlockWriter, "finish", checked_finish)
    return checked


def test_blocks_with_every_header_kind_match_constriction(oracle_finish):
    rng = np.random.default_rng(3)
    blocks = [
        np.array([5, -3, 0]),  # n ≤ 4: varints
        np.zeros(40, np.int64),  # L = 0
        np.r_[rng.integers(-3, 4, 50), 16384, -16384],  # L = 2^14: the largest model
        np.r_[rng.integers(-3, 4, 50), 16385],  # L > 2^14: the escape to varints
        np.r_[np.zeros(30, np.int64), 1],  # L = 1
        np.r_[rng.integers(-(2**31), 2**31, 20)],  # int32 extremes through the escape
        np.rint(rng.laplace(0, 6, 500)).astype(np.int64),
    ]
    for skew in (False, True):
        data = _rans.encode_blocks(blocks, skew=skew)
        got = _rans.decode_blocks(data, [b.size for b in blocks], what="T", offset=0, skew=skew)
        for a, b in zip(got, blocks):
            np.testing.assert_array_equal(a, b)
    assert len(oracle_finish) == 2


def test_stream_errors_name_the_payload():
    blocks = [np.rint(np.random.default_rng(1).laplace(0, 4, 300)).astype(np.int64)]
    data = _rans.encode_blocks(blocks)
    sizes = [300]
    with pytest.raises(apca.ApcaFormatError, match="data left"):  # a symbol short
        _rans.decode_blocks(data, [299], what="T", offset=0)
    with pytest.raises(apca.ApcaFormatError, match="data left"):  # a word too many
        _rans.decode_blocks(data[:-4] + b"\x01\0\0\0" + data[-4:], sizes, what="T", offset=0)
    with pytest.raises(apca.ApcaFormatError, match="zero word"):
        _rans.decode_blocks(data + bytes(4), sizes, what="T", offset=0)
    with pytest.raises(apca.ApcaFormatError, match="whole words"):
        _rans.decode_blocks(data + b"\x01", sizes, what="T", offset=0)
    with pytest.raises(apca.ApcaFormatError, match="data left"):  # a word missing
        _rans.decode_blocks(data[:-8] + data[-4:], sizes, what="T", offset=0)
    bad = bytearray(data)
    bad[4] |= 0x80  # decay index ≥ 64 in a codec-2 model word (bit 23)
    with pytest.raises(apca.ApcaFormatError, match="decay index") as info:
        _rans.decode_blocks(bytes(bad), sizes, what="T", offset=100)
    assert info.value.offset == 102  # the model word's byte, after H and the varint L


def _reencoded(data: bytes) -> tuple[dict, dict]:
    """(the file's ANS payloads, the same codes packed again by this encoder)."""
    head, payloads, levels, parts = _decode.ans_codes(data)
    skew = head["entropy"] == 3
    _, _, w_rows = _payloads.unpack_bases(
        *payloads["BASES"], ks=head["k"], q_mean=parts[0], levels=levels, skew=skew
    )
    packed = _payloads.pack_streams(
        *parts, levels, head["predict_w"], w_rows, entropy=head["entropy"]
    )
    return {n: p for n, (p, _) in payloads.items()}, packed


ANS_VECTORS = [
    name
    for name, entry in json.loads((VECTORS / "vectors.json").read_text()).items()
    if entry["version"] != "1.0"
]


@pytest.mark.parametrize("name", ANS_VECTORS)
def test_vector_payloads_pack_again_to_the_same_bytes(name, oracle_finish):
    original, packed = _reencoded((VECTORS / f"{name}.apca").read_bytes())
    assert packed == original and oracle_finish


@pytest.mark.data
@pytest.mark.skipif(not DATA.exists(), reason="needs ../shared/data/anim")
# One clip in the suite (about 20 s); benchmarks/decode_peers.py checks all four for equal bytes.
@pytest.mark.parametrize("clip", ["horse-gallop"])
def test_shared_clips_code_as_constriction_does(clip, oracle_finish):
    anim = apca.read_animation(DATA / f"{clip}.npz")
    data = apca.encode(anim.frames, faces=anim.faces, kg=0.5)  # every payload tried is checked
    original, packed = _reencoded(data)
    assert packed == original and len(oracle_finish) > 4
