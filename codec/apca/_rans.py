"""The adaptive lossless stage of entropy codecs 2 and 3: signed integer blocks <-> bytes (rANS).

Each block (one context: e.g. one activity class of one basis row) is modelled by its own
probability of zero and a two-sided geometric tail over [−L, L] whose decay the encoder picks
from a fixed table of 64 values; the decoder rebuilds the same table from three header bytes
(the zero probability is a parameter of its own because real blocks hold more zeros than a
discrete Laplace).

Block header (spec/apca.md §6.3): a block of n ≤ 4 values is stored as n zigzag LEB128 varints.
Otherwise a varint L = max |symbol|; L = 0: all zero; L > 2^14: n zigzag varints follow; else
three bytes z | j << 12 (P(0) index z < 4096, decay index j < 64; entropy codec 3 adds a sign
index s << 18, P(+m)/P(±m) = (2s + 1)/128). Then the ANS words of all model-coded blocks,
uint32 little-endian, decoded in block order. Codec 3's context rows (`_contexts.py`) write model
headers alone (`BlockWriter.model`) and push their symbols in their own order.
The model is exact on every platform (integer tables, no transcendental functions):
  P(0) = (z + 1/2)/4096;  g(m) = max(1, ⌊2^31 · ρ_j^(m−1)⌋) by binary powering in 32-bit fixed
  point, ρ_j = RHO[j]/2^16;  P(±m) = (1 − P(0)) · g(m) / (2 Σ g).

The coder itself (rANS with 32-bit words and a 64-bit state, and the 24-bit quantisation of
these probabilities) is compiled in `_rans_kernel`, bit-exact with constriction 0.5, which wrote
the format's first files and is the test oracle. This module keeps the block logic the encoder
needs and the Python `BlockReader`/`BlockWriter` API; whole payloads decode in one compiled
call (`decode_blocks`, `BlockReader.run`).

based on: Duda, "Asymmetric numeral systems: entropy coding combining speed of Huffman coding
with compression rate of arithmetic coding", arXiv:1311.2540, 2013;
Bamler, "Understanding entropy coding with asymmetric numeral systems (ANS): a statistician's
perspective", arXiv:2201.01741, 2022 (the `constriction` library).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._errors import ApcaFormatError

# RHO[j] = 65536 − round(65536 · 2^(−j/4)): ρ_j = 1 − 2^(−j/4) in 16-bit fixed point, written out
# so that no platform's pow() decides the format (j = 0: all mass on 0).
RHO = (
    0,
    10427,
    19195,
    26568,
    32768,
    37982,
    42366,
    46052,
    49152,
    51759,
    53951,
    55794,
    57344,
    58647,
    59743,
    60665,
    61440,
    62092,
    62640,
    63101,
    63488,
    63814,
    64088,
    64318,
    64512,
    64675,
    64812,
    64927,
    65024,
    65105,
    65174,
    65232,
    65280,
    65321,
    65355,
    65384,
    65408,
    65428,
    65445,
    65460,
    65472,
    65482,
    65491,
    65498,
    65504,
    65509,
    65513,
    65517,
    65520,
    65523,
    65525,
    65526,
    65528,
    65529,
    65530,
    65531,
    65532,
    65533,
    65533,
    65534,
    65534,
    65534,
    65535,
    65535,
)
MAX_MAGNITUDE = 1 << 14  # largest |symbol| the ANS model codes; larger blocks are varints
RAW_SIZE = 4  # blocks this small are varints: a model would cost more than the values
_ONE = np.uint64((1 << 32) - 1)


def magnitudes(j: int, top: int) -> np.ndarray:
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


def probabilities(z: int, j: int, top: int, s: int | None = None) -> np.ndarray:
    """P(v) for v = −top..top: P(0) = (z + 1/2)/4096, P(±m) = (1 − P(0)) · g(m) / (2 Σ g);
    with a sign index s (codec 3), P(+m) = (1 − P(0)) · g(m) · (2s + 1) / (128 Σ g) and
    P(−m) = (1 − P(0)) · g(m) · (127 − 2s) / (128 Σ g)."""
    g = magnitudes(j, top)
    p0 = (z + 0.5) / 4096.0
    if s is None:
        side = (g.astype(np.float64) * (1.0 - p0)) / float(2 * int(g.sum(dtype=np.uint64)))
        return np.concatenate([side[::-1], [p0], side])
    total = 128 * int(g.sum(dtype=np.uint64))
    lift = g.astype(np.float64) * (1.0 - p0)
    return np.concatenate(
        [(lift * (127 - 2 * s) / float(total))[::-1], [p0], lift * (2 * s + 1) / float(total)]
    )


def _model(z: int, j: int, top: int, s: int | None = None) -> np.ndarray:
    """The quantised model (cumulative frequencies uint32 [2·top + 2], spec §6.3.2)."""
    from ._rans_kernel import model_cdf

    return model_cdf(z, j, top, -1 if s is None else s)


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


def _sign_index(v: np.ndarray) -> int:
    """s with (2s + 1)/128 closest below the share of positive values among the non-zero ones."""
    nz = np.count_nonzero(v)
    return int(np.clip(np.floor(np.count_nonzero(v > 0) / nz * 64.0), 0, 63)) if nz else 32


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        byte, n = n & 0x7F, n >> 7
        out.append(byte | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _zigzag(v: np.ndarray) -> bytes:
    return b"".join(_varint(int(u)) for u in (v << 1) ^ (v >> 63))


class BlockWriter:
    """Builds one payload: block headers in call order, then the ANS words of every pushed
    symbol run, which the decoder pops in push order. `skew` selects codec 3's model words."""

    def __init__(self, *, skew: bool = False):
        self.skew, self.header, self.coded = skew, bytearray(), []

    def block(self, block: np.ndarray) -> None:
        """One block of integers (any shape, values within int32), coded in full."""
        v = np.asarray(block, dtype=np.int64).ravel()
        if v.size and (v.min() < -(2**31) or v.max() > 2**31 - 1):
            raise ValueError(f"block values must fit in int32, got range [{v.min()}, {v.max()}]")
        if v.size <= RAW_SIZE:
            self.header += _zigzag(v)
            return
        top = int(np.abs(v).max())
        if top > MAX_MAGNITUDE:
            self.header += _varint(top) + _zigzag(v)
            return
        model = self.model(v)
        if model is not None:
            self.push(v, *model)

    def model(self, v: np.ndarray):
        """Header of a model fitted to v (|v| ≤ 2^14): varint L, then the model word when L > 0.
        Returns (L, model) for `push`, or None when v is all zero."""
        top = int(np.abs(v).max()) if v.size else 0
        self.header += _varint(top)
        if not top:
            return None
        z, j = _choose(np.abs(v), top)
        s = _sign_index(v) if self.skew else None
        self.header += (z | j << 12 | (s or 0) << 18).to_bytes(3, "little")
        return top, _model(z, j, top, s)

    def varint(self, n: int) -> None:
        self.header += _varint(n)

    def raw(self, v: np.ndarray) -> None:
        """Values as zigzag varints in the header area (no model)."""
        self.header += _zigzag(np.asarray(v, np.int64))

    def push(self, v: np.ndarray, top: int, model) -> None:
        """Queue symbols v (|v| ≤ top) for the ANS stream under `model`."""
        self.coded.append((np.asarray(v, np.int64) + top, model))

    def finish(self) -> bytes:
        from ._rans_kernel import encode

        symbols = np.concatenate([np.zeros(0, np.int64)] + [v for v, _ in self.coded])
        cdfs = np.concatenate([np.zeros(0, np.uint32)] + [c for _, c in self.coded])
        run_at = np.cumsum([0] + [v.size for v, _ in self.coded], dtype=np.int64)
        cdf_at = np.cumsum([0] + [c.size for _, c in self.coded], dtype=np.int64)
        words = np.empty(symbols.size + 2, np.uint32)
        n = encode(symbols, cdfs, cdf_at, run_at, words)
        return _varint(len(self.header)) + bytes(self.header) + words[:n].astype("<u4").tobytes()


def encode_blocks(blocks: Sequence[np.ndarray], *, skew: bool = False) -> bytes:
    """Code integer blocks (each any shape, values within int32) into one byte string."""
    writer = BlockWriter(skew=skew)
    for block in blocks:
        writer.block(block)
    return writer.finish()


def decode_blocks(
    data: bytes, sizes: Sequence[int], *, what: str, offset: int, skew: bool = False
) -> list[np.ndarray]:
    """Inverse of `encode_blocks` for blocks of the given value counts; int64 arrays (one
    compiled call for the whole payload)."""
    from ._rans_kernel import read_blocks

    reader = BlockReader(data, what=what, offset=offset, skew=skew)
    sizes = np.asarray(sizes, np.int64).reshape(-1)
    flat = reader.run(read_blocks, sizes, skew)
    reader.finish()
    return np.split(flat, np.cumsum(sizes)[:-1]) if sizes.size else []


class BlockReader:
    """Reads the blocks of one payload in order; a block's size may depend on earlier blocks
    (context splitting), so headers are parsed as blocks are requested. The header position,
    the words left and the ANS state live in `st` (see `_rans_kernel`), so whole runs of blocks
    can be handed to a compiled reader (`run`) and resumed here."""

    def __init__(self, data: bytes, *, what: str, offset: int, skew: bool = False):
        from . import _rans_kernel as kernel

        self._k = kernel
        self.what, self.offset, self.skew = what, offset, skew
        self.data = np.frombuffer(data, np.uint8).copy()
        self.st = np.zeros(4, np.int64)
        self.st[kernel.END] = self.data.size
        self.words = np.zeros(0, np.uint32)
        n = self.varint()
        if n > self.data.size - self.pos:
            raise ApcaFormatError(
                f"{what}: block header area of {n} bytes exceeds the payload", offset=offset
            )
        self.end = self.pos + n
        self.st[kernel.END] = self.end
        words = self.data[self.end :]
        if words.size % 4:
            raise ApcaFormatError(
                f"{what}: ANS stream of {words.size} bytes is not whole words",
                offset=offset + self.end,
            )
        self.words = words.view("<u4").astype(np.uint32)
        if self.words.size and self.words[-1] == 0:
            raise ApcaFormatError(
                f"{what}: ANS stream ends in a zero word", offset=offset + self.data.size - 4
            )
        kernel.start(self.words, self.st)

    @property
    def pos(self) -> int:
        return int(self.st[self._k.POS])

    def _fail(self, message: str):
        raise ApcaFormatError(f"{self.what}: {message}", offset=self.offset + self.pos)

    def run(self, kernel, *args):
        """kernel(data, words, st, *args), a compiled reader of `_rans_kernel`; its ValueError
        becomes an ApcaFormatError at the header position it stopped at."""
        try:
            return kernel(self.data, self.words, self.st, *args)
        except ValueError as err:
            self._fail(str(err))

    def varint(self) -> int:
        try:
            return int(self._k.varint(self.data, self.words, self.st))
        except ValueError as err:
            self._fail(str(err))

    def raw(self, n: int) -> np.ndarray:
        """n zigzag varints from the header area."""
        out = np.empty(int(n), np.int64)
        self.run(self._k.raw_into, out, 0, int(n))
        return out

    def read(self, size: int) -> np.ndarray:
        """The next block of `size` values (int64)."""
        out = np.empty(int(size), np.int64)
        self.run(self._k.read_block, out, 0, int(size), self.skew)
        return out

    def model(self):
        """A model header (`BlockWriter.model`): (L, model), or None for an all-zero run."""
        top = self.varint()
        if top > MAX_MAGNITUDE:
            self._fail(f"expected a model bound ≤ {MAX_MAGNITUDE}, got {top}")
        return (top, self._model_word(top)) if top else None

    def _model_word(self, top: int) -> np.ndarray:
        return self.run(self._k.model_word, int(top), self.skew)

    def decode(self, top: int, model, size: int) -> np.ndarray:
        """`size` symbols of one model from the ANS stream, as int64 values in [−top, top]."""
        out = np.empty(int(size), np.int64)
        self._k.decode_into(self.words, self.st, model, int(top), out, 0, int(size), 1)
        return out

    def finish(self) -> None:
        """Check that the headers and the ANS stream were consumed exactly."""
        if self.pos != self.end:
            self._fail(f"{self.end - self.pos} unread block header bytes")
        if self.st[self._k.STATE] or self.st[self._k.WORD]:
            self._fail("ANS stream has data left after the last symbol")
