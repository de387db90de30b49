"""The adaptive lossless stage of format 1.1: signed integer blocks <-> bytes with rANS.

Each block (one context: e.g. one basis row of one axis) is modelled by a two-sided geometric
(discrete Laplace) distribution over [−L, L] whose decay the encoder picks from a fixed table of
64 values by the block's exact code length; the decoder rebuilds the same integer frequency
table, so the model is parameter-adaptive per block at a cost of one or two header bytes.
Entropy coding is asymmetric numeral systems (Duda 2013) through `constriction` (Bamler 2022).

Block header (spec/apca.md, "ANS blocks"): per block, a LEB128 varint L = max |symbol|; when
L > 0, one byte j (0 ≤ j < 64) selecting the decay. Then the ANS words, uint32 little-endian.
Frequencies are integers computed exactly (no floating-point transcendental functions), so every
platform decodes the same symbols:
  ρ_j = RHO[j] / 2^16;  f(m) = max(1, ⌊2^32 · ρ_j^m⌋) by binary powering in 32-bit fixed point;
  P(s) = f(|s|) / Σ_{s'=−L..L} f(|s'|).
"""

from __future__ import annotations

from collections.abc import Sequence

import constriction
import numpy as np

from ._errors import ApcaFormatError

# RHO[j] = 65536 − round(65536 · 2^(−j/4)): ρ_j = 1 − 2^(−j/4) in 16-bit fixed point, written out
# so that no platform's pow() decides the format (j = 0: all mass on 0).
RHO = (
    0, 10427, 19195, 26568, 32768, 37982, 42366, 46052, 49152, 51759, 53951, 55794, 57344, 58647,
    59743, 60665, 61440, 62092, 62640, 63101, 63488, 63814, 64088, 64318, 64512, 64675, 64812,
    64927, 65024, 65105, 65174, 65232, 65280, 65321, 65355, 65384, 65408, 65428, 65445, 65460,
    65472, 65482, 65491, 65498, 65504, 65509, 65513, 65517, 65520, 65523, 65525, 65526, 65528,
    65529, 65530, 65531, 65532, 65533, 65533, 65534, 65534, 65534, 65535, 65535,
)
MAX_MAGNITUDE = 1 << 20  # largest |symbol| this stage codes (format limit)
_ONE = np.uint64((1 << 32) - 1)


def _magnitudes(j: int, top: int) -> np.ndarray:
    """g(m) = max(1, ⌊2^31 · ρ_j^(m−1)⌋) for m = 1..top (uint64), by binary powering in 32-bit
    fixed point: exact integers, so every platform builds the same table."""
    m = np.arange(top, dtype=np.uint64)
    acc = np.full(top, np.uint64(1 << 31), dtype=np.uint64)
    r = np.uint64(RHO[j] << 16)
    for b in range(max(int(top) - 1, 0).bit_length()):
        on = ((m >> np.uint64(b)) & np.uint64(1)).astype(bool)
        acc = np.where(on, (acc * r) >> np.uint64(32), acc)
        r = (r * r) >> np.uint64(32)
    return np.maximum(acc, np.uint64(1))


def _probabilities(z: int, j: int, top: int) -> np.ndarray:
    """P(s) for s = −top..top: P(0) = (z + 1/2)/4096, P(±m) = (1 − P(0)) · g(m) / (2 Σ g)."""
    g = _magnitudes(j, top)
    total = 2 * int(g.sum(dtype=np.uint64))
    p0 = (z + 0.5) / 4096.0
    side = (g.astype(np.float64) * (1.0 - p0)) / float(total)
    return np.concatenate([side[::-1], [p0], side])


def _model(z: int, j: int, top: int):
    return constriction.stream.model.Categorical(_probabilities(z, j, top), perfect=False)


def _choose(mags: np.ndarray, top: int) -> tuple[int, int]:
    """(z, j) with the fewest bits for these magnitudes (the encoder's choice only)."""
    hist = np.bincount(mags, minlength=top + 1).astype(np.float64)
    z = int(np.clip(np.floor(hist[0] / mags.size * 4096.0), 0, 4095))
    best, best_bits = 0, np.inf
    for j in range(64):
        g = _magnitudes(j, top).astype(np.float64)
        bits = float(hist[1:] @ -np.log2(g / g.sum()))
        if bits < best_bits:
            best, best_bits = j, bits
    return z, best


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def encode_blocks(blocks: Sequence[np.ndarray]) -> bytes:
    """Code integer blocks (each any shape, values in ±2^20) into one byte string."""
    header, coded = bytearray(), []
    for block in blocks:
        v = np.asarray(block, dtype=np.int64).ravel()
        top = int(np.abs(v).max()) if v.size else 0
        if top > MAX_MAGNITUDE:
            raise ValueError(f"block values must lie in ±{MAX_MAGNITUDE}, got magnitude {top}")
        header += _varint(top)
        if top:
            z, j = _choose(np.abs(v), top)
            header += (z | j << 12).to_bytes(3, "little")
            coded.append((v + top, _model(z, j, top)))
    coder = constriction.stream.stack.AnsCoder()
    for symbols, model in reversed(coded):
        coder.encode_reverse(symbols.astype(np.int32), model)
    return bytes(header) + coder.get_compressed().astype("<u4").tobytes()


def decode_blocks(data: bytes, sizes: Sequence[int], *, what: str, offset: int) -> list[np.ndarray]:
    """Inverse of `encode_blocks` for blocks of the given value counts; int64 arrays."""
    pos, plan = 0, []
    for size in sizes:
        top, shift = 0, 0
        while True:
            if pos >= len(data) or shift > 21:
                raise ApcaFormatError(f"{what}: block header truncated or overlong", offset=offset + pos)
            byte = data[pos]
            pos += 1
            top |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                break
        if top > MAX_MAGNITUDE:
            raise ApcaFormatError(f"{what}: block magnitude {top} exceeds {MAX_MAGNITUDE}", offset=offset + pos)
        z = j = 0
        if top:
            if pos + 3 > len(data):
                raise ApcaFormatError(f"{what}: expected a 3-byte block model, got end of data", offset=offset + pos)
            word = int.from_bytes(data[pos : pos + 3], "little")
            z, j = word & 0xFFF, word >> 12
            if j >= 64:
                raise ApcaFormatError(f"{what}: expected decay index < 64, got {j}", offset=offset + pos)
            pos += 3
        plan.append((int(size), top, z, j))
    words = data[pos:]
    if len(words) % 4:
        raise ApcaFormatError(f"{what}: ANS stream of {len(words)} bytes is not whole words", offset=offset + pos)
    stream = np.frombuffer(words, "<u4").astype(np.uint32)
    if stream.size and stream[-1] == 0:
        raise ApcaFormatError(f"{what}: ANS stream ends in a zero word", offset=offset + len(data) - 4)
    decoder = constriction.stream.stack.AnsCoder(stream)
    out = []
    for size, top, z, j in plan:
        if top == 0 or size == 0:
            out.append(np.zeros(size, dtype=np.int64))
            continue
        out.append(decoder.decode(_model(z, j, top), size).astype(np.int64) - top)
    if not decoder.is_empty():
        raise ApcaFormatError(f"{what}: ANS stream has data left after the last symbol", offset=offset + pos)
    return out
