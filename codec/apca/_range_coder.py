"""The adaptive lossless stage of format 1.1: signed integer blocks <-> bytes with rANS.

Each block (one context: e.g. one activity class of one basis row) is modelled by its own
probability of zero and a two-sided geometric tail over [−L, L] whose decay the encoder picks
from a fixed table of 64 values; the decoder rebuilds the same table from three header bytes.
(The zero-probability parameter closed most of the 16 % gap of a pure discrete Laplace to the
blocks' empirical entropy: 4 % left on horse-gallop.)
Entropy coding is asymmetric numeral systems (Duda 2013) through `constriction` (Bamler 2022).

Block header (spec/apca.md §6.3): a block of n ≤ 4 values is stored as n zigzag LEB128 varints.
Otherwise a varint L = max |symbol|; L = 0: all zero; L > 2^14: n zigzag varints follow; else
three bytes z | j << 12 (P(0) index z < 4096, decay index j < 64). Then the ANS words of all
model-coded blocks, uint32 little-endian, decoded in block order.
The model is exact on every platform (integer tables, no transcendental functions):
  P(0) = (z + 1/2)/4096;  g(m) = max(1, ⌊2^31 · ρ_j^(m−1)⌋) by binary powering in 32-bit fixed
  point, ρ_j = RHO[j]/2^16;  P(±m) = (1 − P(0)) · g(m) / (2 Σ g).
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
MAX_MAGNITUDE = 1 << 14  # largest |symbol| the ANS model codes; larger blocks are varints
RAW_SIZE = 4  # blocks this small are varints: a model would cost more than the values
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


_LOG_RHO = np.log2(np.maximum(np.array(RHO, np.float64), 1.0) / 65536.0)


def _choose(mags: np.ndarray, top: int) -> tuple[int, int]:
    """(z, j) with about the fewest bits for these magnitudes (the encoder's choice only):
    the geometric cost in closed form, −Σ(m−1)·log2 ρ + n₁·log2 Σ_{m<top} ρ^m, for all 64 ρ."""
    n0 = int(np.count_nonzero(mags == 0))
    z = int(np.clip(np.floor(n0 / mags.size * 4096.0), 0, 4095))
    nz = mags[mags > 0]
    s1, n1 = float((nz - 1).sum()), nz.size
    rho = 2.0**_LOG_RHO
    with np.errstate(divide="ignore", invalid="ignore"):
        norm = np.where(rho < 1.0, (1.0 - rho**top) / (1.0 - rho), float(top))
        bits = -s1 * np.where(rho > 0, _LOG_RHO, -1e9) + n1 * np.log2(np.maximum(norm, 1.0))
    bits[0] = 0.0 if s1 == 0 else np.inf  # ρ = 0 puts all non-zero mass on ±1
    return z, int(np.argmin(bits))


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _zigzag(v: np.ndarray) -> bytes:
    return b"".join(_varint(int(u)) for u in (v << 1) ^ (v >> 63))


def encode_blocks(blocks: Sequence[np.ndarray]) -> bytes:
    """Code integer blocks (each any shape, values within int32) into one byte string."""
    header, coded = bytearray(), []
    for block in blocks:
        v = np.asarray(block, dtype=np.int64).ravel()
        if v.size and (v.min() < -(2**31) or v.max() > 2**31 - 1):
            raise ValueError(f"block values must fit in int32, got range [{v.min()}, {v.max()}]")
        if v.size <= RAW_SIZE:
            header += _zigzag(v)
            continue
        top = int(np.abs(v).max())
        header += _varint(top)
        if top > MAX_MAGNITUDE:
            header += _zigzag(v)
        elif top:
            z, j = _choose(np.abs(v), top)
            header += (z | j << 12).to_bytes(3, "little")
            coded.append((v + top, _model(z, j, top)))
    coder = constriction.stream.stack.AnsCoder()
    for symbols, model in reversed(coded):
        coder.encode_reverse(symbols.astype(np.int32), model)
    return _varint(len(header)) + bytes(header) + coder.get_compressed().astype("<u4").tobytes()


def decode_blocks(data: bytes, sizes: Sequence[int], *, what: str, offset: int) -> list[np.ndarray]:
    """Inverse of `encode_blocks` for blocks of the given value counts; int64 arrays."""
    reader = BlockReader(data, what=what, offset=offset)
    out = [reader.read(n) for n in sizes]
    reader.finish()
    return out


class BlockReader:
    """Reads the blocks of one payload in order; a block's size may depend on earlier blocks
    (context splitting), so headers are parsed as blocks are requested."""

    def __init__(self, data: bytes, *, what: str, offset: int):
        self.data, self.what, self.offset, self.pos = bytes(data), what, offset, 0
        n = self._varint()
        if n > len(self.data) - self.pos:
            raise ApcaFormatError(f"{what}: block header area of {n} bytes exceeds the payload", offset=offset)
        self.end = self.pos + n
        words = self.data[self.end :]
        if len(words) % 4:
            raise ApcaFormatError(f"{what}: ANS stream of {len(words)} bytes is not whole words", offset=offset + self.end)
        stream = np.frombuffer(words, "<u4").astype(np.uint32)
        if stream.size and stream[-1] == 0:
            raise ApcaFormatError(f"{what}: ANS stream ends in a zero word", offset=offset + len(self.data) - 4)
        self.ans = constriction.stream.stack.AnsCoder(stream)

    def _fail(self, message: str):
        raise ApcaFormatError(f"{self.what}: {message}", offset=self.offset + self.pos)

    def _varint(self) -> int:
        value, shift = 0, 0
        limit = getattr(self, "end", len(self.data))
        while True:
            if self.pos >= limit or shift > 35:
                self._fail("block header truncated or overlong varint")
            byte = self.data[self.pos]
            self.pos += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                return value

    def _raw(self, n: int) -> np.ndarray:
        if n > self.end - self.pos:
            self._fail(f"{n} varints cannot fit in {self.end - self.pos} header bytes")
        u = np.array([self._varint() for _ in range(n)], dtype=np.int64)
        if u.size and u.max() >= 2**32:
            self._fail(f"varint value {u.max()} exceeds 32 bits")
        return (u >> 1) ^ -(u & 1)

    def read(self, size: int) -> np.ndarray:
        """The next block of `size` values (int64)."""
        size = int(size)
        if size <= RAW_SIZE:
            return self._raw(size)
        top = self._varint()
        if top > MAX_MAGNITUDE:
            return self._raw(size)
        if top == 0:
            return np.zeros(size, dtype=np.int64)
        if self.pos + 3 > self.end:
            self._fail("expected a 3-byte block model, got end of header")
        word = int.from_bytes(self.data[self.pos : self.pos + 3], "little")
        z, j = word & 0xFFF, word >> 12
        if j >= 64:
            self._fail(f"expected decay index < 64, got {j}")
        self.pos += 3
        try:
            out = self.ans.decode(_model(z, j, top), size).astype(np.int64) - top
        except (ValueError, RuntimeError) as err:  # constriction's report of an invalid stream
            self._fail(f"invalid ANS stream ({err})")
        return out

    def finish(self) -> None:
        """Check that the headers and the ANS stream were consumed exactly."""
        if self.pos != self.end:
            self._fail(f"{self.end - self.pos} unread block header bytes")
        if not self.ans.is_empty():
            self._fail("ANS stream has data left after the last symbol")
