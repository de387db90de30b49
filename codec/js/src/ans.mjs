// The lossless stage of entropy codecs 2 and 3 (spec/apca.md §6.3, §6.5): the geometric-tail
// categorical models, their 24-bit fixed-point quantisation and the 32-bit-word rANS decoder
// (Duda 2013, "Asymmetric numeral systems"), stack convention: words are popped from the end.

import { ApcaFormatError, Cursor } from './bytes.mjs';

const PRECISION = 24;
const ONE = 1 << PRECISION; // 2^24
const MASK = ONE - 1;
const TWO32 = 4294967296;

/** Largest L coded through a model; above it the block is stored as varints (§6.3). */
export const MAX_MODEL_L = 16384;

/** RHO[j] = 65536 − round(65536 · 2^(−j/4)), j = 0..63 (§6.3). */
export const RHO = Array.from({ length: 64 }, (_, j) => 65536 - Math.round(65536 * 2 ** (-j / 4)));

/** floor(a · b / 2^32) for integers 0 ≤ a, b < 2^32, exact in binary64. */
function mulhi32(a, b) {
  const bh = Math.floor(b / 65536);
  const bl = b % 65536;
  return Math.floor((a * bh + Math.floor((a * bl) / 65536)) / 65536);
}

// Per j: g(m) for m = 1..len (index m − 1) and prefix sums, grown on demand; g does not depend
// on L, only on j and m.
const G_CACHE = new Map();

function gTable(j, L) {
  let entry = G_CACHE.get(j);
  if (entry && entry.g.length >= L) return entry;
  const size = Math.max(L, entry ? entry.g.length * 2 : 64);
  // r^(2^b) in 32-bit fixed point, b = 0..14 (m − 1 < 2^14 + 1 needs 15 bits).
  const powers = [];
  let r = RHO[j] * 65536;
  for (let b = 0; b < 16; b++) {
    powers.push(r);
    r = mulhi32(r, r);
  }
  const g = new Float64Array(size);
  const prefix = new Float64Array(size + 1);
  for (let m = 1; m <= size; m++) {
    let acc = 2147483648;
    let e = m - 1;
    for (let b = 0; e > 0 && acc > 0; b++, e >>>= 1) if (e & 1) acc = mulhi32(acc, powers[b]);
    g[m - 1] = acc > 1 ? acc : 1;
    prefix[m] = prefix[m - 1] + g[m - 1];
  }
  entry = { g, prefix };
  G_CACHE.set(j, entry);
  return entry;
}

// The binary64 probabilities of modelCdf, reused: a row of codec 3 builds up to 8 models.
let P_SCRATCH = new Float64Array(64);

/**
 * The quantised CDF of the model over s ∈ [−L, L] (index s + L), as constriction 0.5's
 * `Categorical(perfect=False)` builds it from binary64 probabilities: every symbol gets one
 * slot plus ⌊cum · (2^24 − N) / Σp⌋ of the rest, cum the running binary64 sum of the
 * probabilities before it. Returns {cdf: Int32Array of N + 1 entries (cdf[N] = 2^24), lut, shift}:
 * lut[b] is the last symbol whose cdf is ≤ b · 2^shift, where a decoder's search starts.
 *
 * `word` is the 3-byte model word; `signed` selects §6.5's sign-skewed model (codec 3).
 */
export function modelCdf(L, word, signed) {
  const z = word & 0xfff;
  const j = (word >>> 12) & 63;
  const s = signed ? word >>> 18 : 0;
  const { g, prefix } = gTable(j, L);
  const n = 2 * L + 1;
  if (P_SCRATCH.length < n) P_SCRATCH = new Float64Array(Math.max(n, 2 * P_SCRATCH.length));
  const p = P_SCRATCH; // every entry < n is written below
  const p0 = (z + 0.5) / 4096;
  const q = 1 - p0;
  p[L] = p0;
  if (signed) {
    const den = 128 * prefix[L];
    const up = 2 * s + 1;
    const down = 127 - 2 * s;
    for (let m = 1; m <= L; m++) {
      const qg = q * g[m - 1];
      p[L + m] = (qg * up) / den;
      p[L - m] = (qg * down) / den;
    }
  } else {
    const den = 2 * prefix[L];
    for (let m = 1; m <= L; m++) {
      const v = (q * g[m - 1]) / den;
      p[L + m] = v;
      p[L - m] = v;
    }
  }
  let norm = 0;
  for (let i = 0; i < n; i++) norm += p[i];
  const scale = (ONE - n) / norm;
  const cdf = new Int32Array(n + 1);
  let cum = 0;
  for (let i = 0; i < n; i++) {
    cdf[i] = Math.trunc(cum * scale) + i;
    cum += p[i];
  }
  cdf[n] = ONE;
  for (let i = 0; i < n; i++) {
    if (cdf[i + 1] <= cdf[i]) throw new ApcaFormatError(`ANS model (L=${L}, word 0x${word.toString(16)}) is not invertible`);
  }
  const bits = Math.min(12, Math.max(4, Math.ceil(Math.log2(n)) + 1));
  const shift = PRECISION - bits;
  const lut = new Int32Array(1 << bits);
  for (let b = 0, sym = 0; b < 1 << bits; b++) {
    const q = b << shift;
    while (cdf[sym + 1] <= q) sym++;
    lut[b] = sym;
  }
  return { cdf, lut, shift };
}

/** constriction's AnsCoder<u32, u64> decoder over the stream's words (a stack). */
export class AnsDecoder {
  constructor(bytes, start, end, what) {
    if ((end - start) % 4 !== 0) {
      throw new ApcaFormatError(`${what}: ANS stream of ${end - start} bytes is not whole 32-bit words`, start);
    }
    this.what = what;
    this.start = start;
    const n = (end - start) / 4;
    const words = new Uint32Array(n);
    const dv = new DataView(bytes.buffer, bytes.byteOffset + start, end - start);
    for (let i = 0; i < n; i++) words[i] = dv.getUint32(4 * i, true);
    this.words = words;
    this.ptr = n;
    // state = hi · 2^32 + lo
    this.hi = 0;
    this.lo = 0;
    if (n > 0) {
      const first = words[--this.ptr];
      if (first === 0) throw new ApcaFormatError(`${what}: ANS stream ends in a zero word`, end - 4);
      this.lo = first;
      if (this.ptr > 0) {
        this.hi = this.lo;
        this.lo = words[--this.ptr];
      }
    }
  }

  /**
   * Decodes the symbols of model (over [−L, L]) into out[index[q]] for q in [from, to), each
   * (s − L) · sign[index[q]], or into out[q] when index is null (§6.3.3's step per symbol: the
   * symbol a with cdf[a] ≤ x mod 2^24 < cdf[a + 1] from the lookup table's start, then
   * x = ⌊x / 2^24⌋ · f + (x mod 2^24) − cdf[a] with x = hi · 2^32 + lo split so that every
   * product stays below 2^53 (floors, not %: a binary64 remainder is a slow library call), then
   * a refill when x < 2^32 and words are left).
   */
  runAt(model, L, out, index, from, to, sign) {
    const { cdf, lut, shift } = model;
    const words = this.words;
    let hi = this.hi;
    let lo = this.lo;
    let ptr = this.ptr;
    for (let q = from; q < to; q++) {
      const quantile = lo & MASK;
      let a = lut[quantile >>> shift];
      while (cdf[a + 1] <= quantile) a++;
      const c0 = cdf[a];
      const prob = cdf[a + 1] - c0;
      const y = (hi >>> 16) * prob;
      const yh = Math.floor(y / 256);
      const x = (((hi & 0xffff) << 8) | (lo >>> 24)) * prob + (quantile - c0) + (y - yh * 256) * ONE;
      const xh = Math.floor(x / TWO32);
      hi = yh + xh;
      lo = x - xh * TWO32;
      if (hi === 0 && ptr > 0) {
        hi = lo;
        lo = words[--ptr];
      }
      if (index === null) out[q] = a - L;
      else {
        const p = index[q];
        out[p] = sign[p] * (a - L);
      }
    }
    this.hi = hi;
    this.lo = lo;
    this.ptr = ptr;
  }

  isEmpty() {
    return this.hi === 0 && this.lo === 0 && this.ptr === 0;
  }
}

/**
 * The block reader of an ANS payload (§6.3): a varint H, H header bytes, then the rANS words.
 * `signed` is true for codec 3 (§6.5's model word).
 */
export class BlockStream {
  constructor(bytes, start, end, what, signed) {
    const c = new Cursor(bytes, start, end, what);
    const h = c.varint();
    if (h > end - c.pos) {
      throw new ApcaFormatError(`${what}: header area of ${h} bytes, only ${end - c.pos} in the payload`, start);
    }
    this.header = new Cursor(bytes, c.pos, c.pos + h, `${what} header area`);
    this.ans = new AnsDecoder(bytes, c.pos + h, end, what);
    this.signed = signed;
    this.what = what;
  }

  /** Reads one model word after a varint L (1 ≤ L ≤ MAX_MODEL_L); returns the CDF. */
  model(L) {
    const pos = this.header.pos;
    const w = this.header.u24();
    if (!this.signed && w >>> 12 >= 64) {
      throw new ApcaFormatError(`${this.what}: model word's j = ${w >>> 12}, expected < 64`, pos);
    }
    return modelCdf(L, w, this.signed);
  }

  /** Decodes one block of n values into out[0..n) (an Int32Array or Float64Array). */
  block(n, out) {
    const h = this.header;
    if (n <= 4) {
      for (let i = 0; i < n; i++) out[i] = h.zigzag();
      return out;
    }
    const L = h.varint();
    if (L === 0) {
      out.fill(0, 0, n);
    } else if (L > MAX_MODEL_L) {
      for (let i = 0; i < n; i++) out[i] = h.zigzag();
    } else {
      this.ans.runAt(this.model(L), L, out, null, 0, n, null);
    }
    return out;
  }

  /** Checks that every header byte and every ANS word was used (§6.3: the stream MUST be empty). */
  finish() {
    if (this.header.pos !== this.header.end) {
      throw new ApcaFormatError(
        `${this.what}: ${this.header.end - this.header.pos} header byte(s) left after the last block`,
        this.header.pos,
      );
    }
    if (!this.ans.isEmpty()) {
      throw new ApcaFormatError(`${this.what}: ANS stream not empty after the last block`, this.ans.start);
    }
  }
}
