// An independent decoder of the .apca mesh-animation format, written from spec/apca.md alone.
// The model is P_t = A_t (M + Σ_i c_{t,i} B_i) per axis (Lee et al., "3D Animation Compression
// Using Affine Transformation Matrix and Principal Component Analysis", IEICE E90-D(7), 2007),
// or with a skin (1.4, §5.2) P_t(v) = A_t Σ_k w_{v,k} (R_{t,b} Y_t(v) + τ_{t,b}).
//
//   import { decode } from './src/apca.mjs';
//   const { frames, F, V, faces, fps } = decode(bytes);  // frames: Float32Array F·V·3

import { decompress as zstdDecompress } from 'fzstd';

import { BlockStream, MAX_MODEL_L } from './ans.mjs';
import {
  ApcaError,
  ApcaFormatError,
  ApcaVersionError,
  crc32,
  readMsgpackWhole,
  unbox,
} from './bytes.mjs';
import { decodeSweep, decodeTraversal } from './faces.mjs';
import { wasmReconstructor } from './kernel_wasm.mjs';
import { checkFaces, meshLevels, mortonOrder, unpredictLevels } from './predict.mjs';

export { ApcaError, ApcaFormatError, ApcaVersionError };

const MAGIC = [0x41, 0x50, 0x43, 0x41];
const CHUNK = { HEAD: 1, MEAN: 2, BASES: 3, COEFFS: 4, AFFINE: 5, FACES: 6, META: 7, SKIN: 8, JOINTS: 9 };
const MINOR = 6; // the newest minor version this decoder implements
const CHUNK_NAME = Object.fromEntries(Object.entries(CHUNK).map(([k, v]) => [v, k]));
const AXES = 'xyz';

// 2^(−i/8), i = 0..7, correctly rounded to binary64: 2^(−e/8) = EIGHTHS[e mod 8] · 2^(−⌊e/8⌋)
// exactly, where a library pow (V8's among them) may be off by one unit in the last place.
const EIGHTHS = [
  1.0, 0.9170040432046712, 0.8408964152537145, 0.7711054127039704, 0.7071067811865476,
  0.6484197773255048, 0.5946035575013605, 0.5452538663326288,
];

function pow2Eighths(e) {
  return EIGHTHS[e % 8] * 2 ** -Math.floor(e / 8);
}

// ---------------------------------------------------------------------------------------------
// Container (§2, §3)

function u32(bytes, pos) {
  return (bytes[pos] | (bytes[pos + 1] << 8) | (bytes[pos + 2] << 16) | (bytes[pos + 3] << 24)) >>> 0;
}

/** Parses the preamble and chunk table; returns {major, minor, chunks: [{type, flags, start, length}]}. */
export function readContainer(bytes) {
  if (!(bytes instanceof Uint8Array)) throw new TypeError('decode: bytes must be a Uint8Array');
  if (bytes.length < 20) throw new ApcaFormatError(`file of ${bytes.length} bytes, expected at least 20`, 0);
  for (let i = 0; i < 4; i++) {
    if (bytes[i] !== MAGIC[i]) throw new ApcaFormatError('magic: expected "APCA"', 0);
  }
  const major = bytes[4];
  const minor = bytes[5];
  if (major !== 1) throw new ApcaVersionError(`version ${major}.${minor}: this decoder implements major version 1`);
  const flags = bytes[6] | (bytes[7] << 8);
  if (flags !== 0) throw new ApcaFormatError(`flags: expected 0, got 0x${flags.toString(16)}`, 6);
  const total = u32(bytes, 8);
  if (total !== bytes.length) {
    throw new ApcaFormatError(`total_length: header says ${total} bytes, the file has ${bytes.length}`, 8);
  }
  const tableLength = u32(bytes, 12);
  if (20 + tableLength > total) {
    throw new ApcaFormatError(`table_length ${tableLength} runs past the end of the file (${total} bytes)`, 12);
  }
  const tableCrc = u32(bytes, 16);
  const crc = crc32(bytes, 20, 20 + tableLength, crc32(bytes, 0, 16));
  if (crc !== tableCrc) {
    throw new ApcaFormatError(`table_crc: expected 0x${tableCrc.toString(16)}, computed 0x${crc.toString(16)}`, 16);
  }
  const table = readMsgpackWhole(bytes, 20, 20 + tableLength, 'chunk table');
  if (!Array.isArray(table)) throw new ApcaFormatError('chunk table: expected a msgpack array', 20);
  const chunks = [];
  let pos = 20 + tableLength;
  const seen = new Set();
  for (const [i, entry] of table.entries()) {
    if (!Array.isArray(entry) || entry.length !== 4 || !entry.every((x) => Number.isInteger(x) && x >= 0 && x <= 0xffffffff)) {
      throw new ApcaFormatError(`chunk table entry ${i}: expected [type, flags, length, crc] of unsigned 32-bit integers`, 20);
    }
    const [type, cflags, length, ccrc] = entry;
    if (pos + length > total) {
      throw new ApcaFormatError(`chunk ${i} (type ${type}): payload of ${length} bytes runs past the end of the file`, pos);
    }
    // The CRC first, also for a chunk that is skipped (§9.3).
    const got = crc32(bytes, pos, pos + length);
    if (got !== ccrc) {
      throw new ApcaFormatError(
        `chunk ${CHUNK_NAME[type] ?? type}: CRC-32 expected 0x${ccrc.toString(16)}, computed 0x${got.toString(16)}`,
        pos,
      );
    }
    if (type in CHUNK_NAME) {
      if (seen.has(type)) throw new ApcaFormatError(`chunk ${CHUNK_NAME[type]} appears twice`, pos);
      seen.add(type);
    } else if (cflags & 1 && minor > MINOR) {
      // A newer minor version's feature (§8): the file is newer, not damaged.
      throw new ApcaVersionError(`chunk ${i}: unknown required chunk type ${type} of version ${major}.${minor}; this decoder reads 1.${MINOR}`);
    } else if (cflags & 1) {
      throw new ApcaFormatError(`chunk ${i}: unknown chunk type ${type} with the required flag set`, pos);
    }
    chunks.push({ type, flags: cflags, start: pos, length });
    pos += length;
  }
  if (pos !== total) {
    throw new ApcaFormatError(`chunk payloads end at byte ${pos}, total_length is ${total}`, pos);
  }
  if (chunks.length === 0 || chunks[0].type !== CHUNK.HEAD) {
    throw new ApcaFormatError('the first chunk must be HEAD', 20 + tableLength);
  }
  return { major, minor, chunks };
}

// ---------------------------------------------------------------------------------------------
// HEAD (§4)

function headError(msg) {
  return new ApcaFormatError(`HEAD: ${msg}`);
}

function intField(head, key, lo, hi = Number.MAX_SAFE_INTEGER) {
  const v = head.get(key);
  if (!Number.isInteger(v) || v < lo || v > hi) {
    throw headError(`${key} = ${JSON.stringify(v)}, expected an integer in [${lo}, ${hi}]`);
  }
  return v;
}

// HEAD is read with boxed floats: a Number object is a msgpack float, a primitive an integer.
function positive(v, name, allowZero = false, floatOnly = false) {
  const x = v instanceof Number ? v.valueOf() : v;
  if (typeof x !== 'number' || !Number.isFinite(x) || (allowZero ? x < 0 : x <= 0)) {
    throw headError(`${name} = ${JSON.stringify(x)}, expected a finite number ${allowZero ? '≥' : '>'} 0`);
  }
  if (floatOnly && x > 0 && !(v instanceof Number)) throw headError(`${name} = ${x}, expected a msgpack float, not an integer`);
  return x;
}

/** Validates every HEAD field (§4) and returns a plain object. */
export function readHead(map) {
  if (!(map instanceof Map)) throw headError('expected a msgpack map');
  const F = intField(map, 'F', 1);
  const V = intField(map, 'V', 1);
  const T = intField(map, 'T', 0);
  const k = map.get('k');
  if (!Array.isArray(k) || k.length !== 3) throw headError(`k = ${JSON.stringify(k)}, expected 3 integers`);
  for (const ka of k) {
    if (!Number.isInteger(ka) || ka < 0 || ka > Math.min(F, V)) {
      throw headError(`k = ${JSON.stringify(k)}, each expected in [0, min(F, V) = ${Math.min(F, V)}]`);
    }
  }
  const fps = positive(map.get('fps'), 'fps');
  const affine = map.get('affine');
  if (typeof affine !== 'boolean') throw headError(`affine = ${JSON.stringify(affine)}, expected a bool`);
  const entropy = intField(map, 'entropy', 1, 3);
  let predict = 0;
  let predictW = 0;
  let faces = 1;
  if (entropy >= 2) {
    if (map.has('faces')) faces = intField(map, 'faces', 1, 4);
    predict = intField(map, 'predict', 0, 1);
    predictW = intField(map, 'predict_w', 0, 4);
    if (predict === 1 && T === 0) throw headError('predict = 1 requires T > 0');
    if (entropy === 3 && predict !== 1) throw headError('entropy 3 requires predict = 1');
    if (predict === 0) predictW = 0; // encoders write 0; decoders ignore it (§4)
  }
  const steps = map.get('steps');
  if (!(steps instanceof Map)) throw headError('steps: expected a map');
  const triple = (key) => {
    const v = steps.get(key);
    if (!Array.isArray(v) || v.length !== 3) throw headError(`steps.${key}: expected 3 numbers`);
    return v.map((x, a) => positive(x, `steps.${key}[${a}]`, false, true));
  };
  const st = {
    mean: positive(steps.get('mean'), 'steps.mean', false, true),
    bases: triple('bases'),
    coeffs: triple('coeffs'),
    // Since 1.5 lin and trans may be absent without a track (implied 0).
    lin: !affine && !steps.has('lin') ? 0 : positive(steps.get('lin'), 'steps.lin', !affine, true),
    trans: !affine && !steps.has('trans') ? 0 : positive(steps.get('trans'), 'steps.trans', !affine, true),
  };
  if (!affine && (st.lin !== 0 || st.trans !== 0)) {
    throw headError(`steps.lin/trans = ${st.lin}/${st.trans}, expected 0 when affine is false`);
  }
  const encoder = map.get('encoder');
  if (encoder !== undefined && !(encoder instanceof Map)) throw headError('encoder: expected a map');
  let skin = null;
  if (map.has('skin')) {
    const m = map.get('skin');
    if (!(m instanceof Map)) throw headError('skin: expected a map');
    if (entropy < 2) throw headError('skin requires entropy 2 or 3');
    // skin.keys (1.6, §5.4): only with a tree; order 3 only with keys.
    if (m.has('keys') && !m.has('tree')) throw headError('skin.keys requires skin.tree');
    skin = {
      B: intField(m, 'B', 1, 65536),
      K: intField(m, 'K', 1, 16),
      q: intField(m, 'q', 1, 24),
      order: intField(m, 'order', 1, m.has('keys') ? 3 : 2),
      rot: positive(m.get('rot'), 'skin.rot', false, true),
      trans: positive(m.get('trans'), 'skin.trans', false, true),
      tree: m.has('tree') ? intField(m, 'tree', 1, 2) : 0,
      keys: m.has('keys') ? intField(m, 'keys', 1, Math.max(F - 1, 1)) : 0,
    };
  }
  return { F, V, T, k, fps, affine, entropy, predict, predictW, faces, skin, steps: st, encoder: unbox(encoder ?? new Map()) };
}

// ---------------------------------------------------------------------------------------------
// Entropy codec 1: zstd byte planes (§6.1)

/**
 * The declared content size (or null) and the end of the one zstd frame (RFC 8878 §3.1.1) at
 * bytes[start, end), found by walking its block headers.
 */
function zstdFrame(bytes, start, end, what) {
  if (end - start < 6 || u32(bytes, start) !== 0xfd2fb528) {
    throw new ApcaFormatError(`${what}: expected a zstd frame`, start);
  }
  const fhd = bytes[start + 4];
  const fcsFlag = fhd >> 6;
  const single = (fhd >> 5) & 1;
  const checksum = (fhd >> 2) & 1;
  if (fhd & 8) throw new ApcaFormatError(`${what}: zstd frame header's reserved bit is set`, start + 4);
  let p = start + 5 + (single ? 0 : 1) + [0, 1, 2, 4][fhd & 3];
  const size = [single ? 1 : 0, 2, 4, 8][fcsFlag];
  if (p + size > end) throw new ApcaFormatError(`${what}: zstd frame header runs past the payload`, start);
  let content = null;
  if (size > 0) {
    content = 0;
    for (let i = size - 1; i >= 0; i--) content = content * 256 + bytes[p + i];
    if (size === 2) content += 256;
  }
  p += size;
  for (;;) {
    if (p + 3 > end) throw new ApcaFormatError(`${what}: zstd block header runs past the payload`, p);
    const h = bytes[p] | (bytes[p + 1] << 8) | (bytes[p + 2] << 16);
    const type = (h >> 1) & 3;
    const blockSize = h >>> 3;
    p += 3 + (type === 1 ? 1 : type === 3 ? 0 : blockSize);
    if (type === 3) throw new ApcaFormatError(`${what}: reserved zstd block type`, p - 3);
    if (p > end) throw new ApcaFormatError(`${what}: zstd block runs past the payload`, end);
    if (h & 1) break;
  }
  p += checksum ? 4 : 0;
  if (p > end) throw new ApcaFormatError(`${what}: zstd checksum runs past the payload`, end);
  return { content, end: p };
}

/** n signed codes from a zstd byte-plane payload, as an Int32Array. */
function zstdPlanes(bytes, start, end, n, what) {
  const frame = zstdFrame(bytes, start, end, what);
  const declared = frame.content;
  if (frame.end !== end) {
    throw new ApcaFormatError(`${what}: ${end - frame.end} byte(s) after the zstd frame`, frame.end);
  }
  if (declared !== null && declared !== 4 * n) {
    throw new ApcaFormatError(`${what}: zstd frame declares ${declared} bytes, expected 4·${n} = ${4 * n}`, start);
  }
  let raw;
  try {
    raw = zstdDecompress(bytes.subarray(start, end));
  } catch (e) {
    throw new ApcaFormatError(`${what}: zstd: ${e.message}`, start);
  }
  if (raw.length !== 4 * n) {
    throw new ApcaFormatError(`${what}: zstd frame decodes to ${raw.length} bytes, expected ${4 * n}`, start);
  }
  const out = new Int32Array(n);
  for (let i = 0; i < n; i++) {
    const z = (raw[i] | (raw[n + i] << 8) | (raw[2 * n + i] << 16) | (raw[3 * n + i] << 24)) >>> 0;
    out[i] = z & 1 ? -((z >>> 1) + 1) : z >>> 1;
  }
  return out;
}

/** Cumulative sums along the first axis of rows × cols codes (§6.2), in place, int32-checked. */
function cumsumRows(codes, rows, cols, what) {
  for (let i = 1; i < rows; i++) {
    for (let c = 0; c < cols; c++) {
      const v = codes[i * cols + c] + codes[(i - 1) * cols + c];
      if (v > 2147483647 || v < -2147483648) throw new ApcaFormatError(`${what}: code beyond int32 after the predictor`);
      codes[i * cols + c] = v;
    }
  }
  return codes;
}

// ---------------------------------------------------------------------------------------------
// Entropy codecs 2 and 3 (§6.3–§6.5)

const EDGES2 = [1, 3, 8, 20];
const EDGES3 = [1, 2, 4, 7, 11, 17, 28];

function classOf(a, edges) {
  let c = 0;
  while (c < edges.length && edges[c] <= a) c++;
  return c;
}

// classOf(t, EDGES3) for t = 0..28 (t ≥ 28: class 7).
const CLASS3 = Uint8Array.from({ length: 29 }, (_, t) => classOf(t, EDGES3));

function decodeMeanAns(stream, head, lv, what) {
  const V = head.V;
  const mean = new Float64Array(3 * V); // codes, [V, 3]
  const res = new Float64Array(V);
  const code = new Float64Array(V);
  for (let a = 0; a < 3; a++) {
    if (head.predict === 1) {
      const n0 = lv.levelStart[1];
      stream.block(n0, res);
      res.set(stream.block(V - n0, new Float64Array(V - n0)), n0); // by position (level order)
      unpredictLevels(lv, res, head.predictW, code);
    } else {
      const b0 = stream.block(1, new Float64Array(1));
      const b1 = stream.block(V - 1, new Float64Array(V - 1));
      code[0] = b0[0];
      for (let v = 1; v < V; v++) code[v] = code[v - 1] + b1[v - 1];
    }
    for (let v = 0; v < V; v++) mean[3 * v + a] = code[v];
  }
  return mean;
}

// (Small functions: V8 optimises them better than the same loops inside a long one.)

/** a ← ⌊a/2⌋ + |r| after a row (§6.4), by position. */
function updateActivity(act, rpos) {
  for (let p = 0; p < act.length; p++) {
    const r = rpos[p];
    act[p] = Math.floor(act[p] / 2) + (r < 0 ? -r : r);
  }
}

/** Codes from Morton-order differences (`predict` 0): a running sum in position order. */
function unpredictMorton(rpos, order, code) {
  let prev = 0;
  for (let p = 0; p < rpos.length; p++) {
    prev += rpos[p];
    code[order[p]] = prev;
  }
}

/** out[offset + i] = src[offset + i] · step for i < n (binary64). */
function scaledRow(src, step, n, out, offset) {
  for (let i = offset; i < offset + n; i++) out[i] = src[i] * step;
}

/** out[i] = src[i] · step for i < n (binary64). */
function scaled(src, step, n) {
  const out = new Float64Array(n);
  for (let i = 0; i < n; i++) out[i] = src[i] * step;
  return out;
}

/** BASES of codec 2/3: per axis {exps, weights, codes: Float64Array k_a·V (row-major)}. */
function decodeBasesAns(stream, head, lv, morton, what) {
  const V = head.V;
  const out = [];
  for (let a = 0; a < 3; a++) {
    const ka = head.k[a];
    const exps = stream.block(ka, new Float64Array(ka));
    const weights = stream.block(ka, new Float64Array(ka));
    for (let i = 0; i < ka; i++) {
      if (!Number.isInteger(exps[i]) || exps[i] < 0 || exps[i] > 512) {
        throw new ApcaFormatError(`${what}: exponent e_${AXES[a]},${i} = ${exps[i]}, expected in [0, 512]`);
      }
      if (weights[i] < 0 || weights[i] > 4) {
        throw new ApcaFormatError(`${what}: weight w_${AXES[a]},${i} = ${weights[i]}, expected in [0, 4]`);
      }
    }
    const codes = new Float64Array(ka * V);
    const act = new Float64Array(V); // by position (level order or Morton order)
    const rpos = new Float64Array(V); // residuals by position
    const order = head.predict === 1 ? lv.order : morton;
    const scratch = { cls: new Uint8Array(V), sign: new Int8Array(V), byClass: new Uint32Array(V) };
    for (let i = 0; i < ka; i++) {
      if (head.entropy === 2) {
        const cls = new Uint8Array(V);
        const count = [0, 0, 0, 0, 0];
        for (let p = 0; p < V; p++) count[(cls[p] = classOf(act[p], EDGES2))]++;
        const blocks = count.map((n) => stream.block(n, new Float64Array(n)));
        const at = [0, 0, 0, 0, 0];
        for (let p = 0; p < V; p++) rpos[p] = blocks[cls[p]][at[cls[p]]++];
      } else {
        contextRow(stream, lv, act, rpos, scratch, what);
      }
      updateActivity(act, rpos);
      const code = codes.subarray(i * V, (i + 1) * V);
      if (head.predict === 1) unpredictLevels(lv, rpos, weights[i], code);
      else unpredictMorton(rpos, order, code);
    }
    out.push({ exps, weights, codes });
  }
  return out;
}

/** One codec-3 context row (§6.5): residuals by position (level order) into rpos. */
function contextRow(stream, lv, act, rpos, scratch, what) {
  const h = stream.header;
  const { levelStart, nLevels, parStart, parList } = lv;
  const V = levelStart[nLevels];
  const L = h.varint();
  if (L === 0) {
    rpos.fill(0);
    return;
  }
  if (L > MAX_MODEL_L) {
    for (let p = 0; p < V; p++) rpos[p] = h.zigzag();
    return;
  }
  const models = [];
  for (let c = 0; c < 8; c++) {
    const pos = h.pos;
    const Lc = h.varint();
    if (Lc > L) throw new ApcaFormatError(`${what}: class ${c}'s L = ${Lc} above the row's L = ${L}`, pos);
    models.push(Lc > 0 ? { L: Lc, model: stream.model(Lc) } : null);
  }
  const ans = stream.ans;
  const { cls, sign, byClass } = scratch;
  const count = new Int32Array(9);
  for (let l = 0; l < nLevels; l++) {
    const s = levelStart[l];
    const e = levelStart[l + 1];
    count.fill(0);
    for (let p = s; p < e; p++) {
      let t = act[p];
      let sg = 1;
      if (l > 0) {
        let mx = 0;
        let sum = 0;
        for (let k = parStart[p]; k < parStart[p + 1]; k++) {
          const r = rpos[parList[k]]; // a parent, decoded with the level before
          const m = r < 0 ? -r : r;
          if (m > mx) mx = m;
          sum += r;
        }
        t += 2 * mx;
        if (sum < 0) sg = -1;
      }
      const c = t >= 28 ? 7 : CLASS3[t];
      cls[p] = c;
      sign[p] = sg;
      count[c + 1]++;
    }
    // The level's positions by class (a counting sort keeps level order within a class).
    for (let c = 0; c < 8; c++) count[c + 1] += count[c];
    for (let p = s; p < e; p++) byClass[s + count[cls[p]]++] = p;
    // count[c] is now the end of class c's run in byClass (from s).
    for (let c = 0, q = s; c < 8; c++) {
      const end = s + count[c];
      const m = models[c];
      if (m) ans.runAt(m.model, m.L, rpos, byClass, q, end, sign);
      else for (let r = q; r < end; r++) rpos[byClass[r]] = 0;
      q = end;
    }
  }
}

function decodeColumnsAns(stream, F, k, what) {
  // C_a [F, k_a] per axis, codes.
  const out = [];
  for (let a = 0; a < 3; a++) {
    const c = new Float64Array(F * k[a]);
    for (let i = 0; i < k[a]; i++) {
      const d = stream.block(F, new Float64Array(F));
      let acc = 0;
      for (let t = 0; t < F; t++) {
        acc += d[t];
        c[t * k[a] + i] = acc;
      }
    }
    out.push(c);
  }
  return out;
}

function decodeAffineAns(stream, F) {
  // [F, 12] codes: 9 L − I codes then 3 u codes per frame.
  const codes = new Float64Array(12 * F);
  const first = stream.block(12, new Float64Array(12));
  codes.set(first, 0);
  const dl = stream.block(9 * (F - 1), new Float64Array(9 * (F - 1)));
  const du = stream.block(3 * (F - 1), new Float64Array(3 * (F - 1)));
  for (let t = 1; t < F; t++) {
    for (let c = 0; c < 9; c++) codes[12 * t + c] = codes[12 * (t - 1) + c] + dl[9 * (t - 1) + c];
    for (let c = 0; c < 3; c++) codes[12 * t + 9 + c] = codes[12 * (t - 1) + 9 + c] + du[3 * (t - 1) + c];
  }
  return codes;
}

// ---------------------------------------------------------------------------------------------
// SKIN and JOINTS (§6.7) and the skin's model (§5.2)

/** Undoes a time predictor of `order` 1 or 2 on one track component, in place (x[0] given). */
function untime(x, order) {
  if (order === 3) {
    // §6.7 (1.6): predictor of order min(3, t) along the keys, integers (exact in doubles).
    for (let t = 1; t < x.length; t++) {
      if (t === 1) x[t] += x[0];
      else if (t === 2) x[t] += 2 * x[1] - x[0];
      else x[t] += 3 * (x[t - 1] - x[t - 2]) + x[t - 3];
    }
    return;
  }
  let d = 0;
  for (let t = 1; t < x.length; t++) {
    if (order === 2) {
      d += x[t];
      x[t] = x[t - 1] + d;
    } else {
      x[t] += x[t - 1];
    }
  }
}

/** R(Q) of §5.2 row-major into out[o..o+9), binary64 in the spec's operation order. */
function rotation(w, x, y, z, out, o) {
  const n = w * w + x * x + y * y + z * z;
  const s = n > 0 ? 2 / n : 0;
  out[o] = 1 - s * (y * y + z * z);
  out[o + 1] = s * (x * y - w * z);
  out[o + 2] = s * (x * z + w * y);
  out[o + 3] = s * (x * y + w * z);
  out[o + 4] = 1 - s * (x * x + z * z);
  out[o + 5] = s * (y * z - w * x);
  out[o + 6] = s * (x * z - w * y);
  out[o + 7] = s * (y * z + w * x);
  out[o + 8] = 1 - s * (x * x + y * y);
}

function decodeSkin(bytes, span, head) {
  const { F, V } = head;
  const { B, K, q, order, rot, trans } = head.skin;
  const signed = head.entropy === 3;
  const ss = new BlockStream(bytes, ...span(CHUNK.SKIN), 'SKIN', signed);
  const indices = new Int32Array(V * K);
  const codes = new Float64Array(V * K);
  const full = 2 ** q;
  for (let slot = 0; slot < 2 * K - 1; slot++) {
    const d = ss.block(V, new Float64Array(V));
    const k = slot < K ? slot : slot - K;
    let acc = 0;
    for (let v = 0; v < V; v++) {
      acc += d[v];
      if (slot < K) {
        if (acc < 0 || acc >= B) throw new ApcaFormatError(`SKIN: vertex ${v} slot ${k}: bone ${acc}, expected in [0, ${B})`, span(CHUNK.SKIN)[0]);
        indices[v * K + k] = acc;
      } else {
        codes[v * K + k] = acc;
      }
    }
  }
  ss.finish();
  const weights = new Float64Array(V * K);
  for (let v = 0; v < V; v++) {
    let last = full;
    for (let k = 0; k < K - 1; k++) last -= codes[v * K + k];
    codes[v * K + K - 1] = last;
    for (let k = 0; k < K; k++) {
      if (codes[v * K + k] < 0) throw new ApcaFormatError(`SKIN: vertex ${v}'s weight code ${codes[v * K + k]} in slot ${k} is negative`, span(CHUNK.SKIN)[0]);
      weights[v * K + k] = codes[v * K + k] * 2 ** -q;
    }
  }
  const js = new BlockStream(bytes, ...span(CHUNK.JOINTS), 'JOINTS', signed);
  if (head.skin.tree) return decodeTree(js, head, indices, weights, span(CHUNK.JOINTS)[0]);
  const pivots = js.block(3 * B, new Float64Array(3 * B));
  const g = new Float64Array(F * B * 4);
  const d = new Float64Array(F * B * 3);
  g.set(js.block(4 * B, new Float64Array(4 * B)), 0);
  d.set(js.block(3 * B, new Float64Array(3 * B)), 0);
  for (const [track, n] of [[g, 4], [d, 3]]) {
    for (let b = 0; b < B; b++) {
      const r = js.block(n * (F - 1), new Float64Array(n * (F - 1)));
      for (let c = 0; c < n; c++) {
        const x = new Float64Array(F);
        x[0] = track[n * b + c];
        for (let t = 1; t < F; t++) x[t] = r[n * (t - 1) + c];
        untime(x, order);
        for (let t = 0; t < F; t++) track[(t * B + b) * n + c] = x[t];
      }
    }
  }
  js.finish();
  const rotations = new Float64Array(F * B * 4);
  const R = new Float64Array(F * B * 9);
  const translations = new Float64Array(F * B * 3);
  for (let t = 0; t < F; t++) {
    for (let b = 0; b < B; b++) {
      const i = t * B + b;
      for (let c = 0; c < 4; c++) rotations[4 * i + c] = g[4 * i + c] * rot;
      rotation(rotations[4 * i], rotations[4 * i + 1], rotations[4 * i + 2], rotations[4 * i + 3], R, 9 * i);
      const c0 = pivots[3 * b] * trans;
      const c1 = pivots[3 * b + 1] * trans;
      const c2 = pivots[3 * b + 2] * trans;
      for (let a = 0; a < 3; a++) {
        const turned = R[9 * i + 3 * a] * c0 + R[9 * i + 3 * a + 1] * c1 + R[9 * i + 3 * a + 2] * c2;
        translations[3 * i + a] = (d[3 * i + a] * trans + [c0, c1, c2][a]) - turned;
      }
    }
  }
  return { B, K, q, order, indices, weights, rotations, translations, R };
}

/** a ⊗ b (Hamilton, w x y z) of a[i..i+4) and b[j..j+4) into out[o..o+4), §5.3's order. */
function quaternionProduct(a, i, b, j, out, o) {
  const [aw, ax, ay, az] = [a[i], a[i + 1], a[i + 2], a[i + 3]];
  const [bw, bx, by, bz] = [b[j], b[j + 1], b[j + 2], b[j + 3]];
  out[o] = aw * bw - ax * bx - ay * by - az * bz;
  out[o + 1] = aw * bx + ax * bw + ay * bz - az * by;
  out[o + 2] = aw * by - ax * bz + ay * bw + az * bx;
  out[o + 3] = aw * bz + ax * by - ay * bx + az * bw;
}

/** The key frames of spacing s over F frames (§5.4): 0, s, 2s, … below F − 1, then F − 1. */
function keyFrames(F, s) {
  if (F <= 1) return [0];
  const keys = [];
  for (let t = 0; t < F - 1; t += s) keys.push(t);
  keys.push(F - 1);
  return keys;
}

/** Per-frame values [F · m] of key values x [n · m] (§5.4): uniform Catmull-Rom, the keys
 * extended linearly by one at each end (x_−1 = 2 x_0 − x_1, x_n = 2 x_{n−1} − x_{n−2}). */
function interpolateKeys(keyed, keys, F, m) {
  const n = keys.length;
  const out = new Float64Array(F * m);
  if (n < 2) {
    out.set(keyed.subarray(0, F * m));
    return out;
  }
  const x = new Float64Array((n + 2) * m); // x[(j + 1) · m + c] is key j's
  x.set(keyed.subarray(0, n * m), m);
  for (let c = 0; c < m; c++) {
    x[c] = 2 * keyed[c] - keyed[m + c];
    x[(n + 1) * m + c] = 2 * keyed[(n - 1) * m + c] - keyed[(n - 2) * m + c];
  }
  for (let j = 0; j < n; j++) out.set(keyed.subarray(j * m, (j + 1) * m), keys[j] * m);
  for (let j = 0; j + 1 < n; j++) {
    const L = keys[j + 1] - keys[j];
    const at = [j, j + 1, j + 2, j + 3].map((k) => k * m);
    for (let i = 1; i < L; i++) {
      const u = i / L;
      const u2 = u * u;
      const u3 = u2 * u;
      const a0 = ((2 * u2 - u) - u3) * 0.5;
      const a1 = ((3 * u3 - 5 * u2) + 2) * 0.5;
      const a2 = ((4 * u2 + u) - 3 * u3) * 0.5;
      const a3 = (u3 - u2) * 0.5;
      const o = (keys[j] + i) * m;
      for (let c = 0; c < m; c++) {
        out[o + c] = ((a0 * x[at[0] + c] + a1 * x[at[1] + c]) + a2 * x[at[2] + c]) + a3 * x[at[3] + c];
      }
    }
  }
  return out;
}

/** JOINTS of a hierarchy (1.5, §5.3, §6.7): parents, pivots, local tracks, composed root to leaf. */
function decodeTree(js, head, indices, weights, at) {
  const { F } = head;
  const { B, K, q, order, rot, trans, tree } = head.skin;
  // With skin.keys (1.6, §6.7) parents as (b − 1) − π, pivots after their parents', hinge
  // frames as y and z codes (x = 0).
  const keyed = head.skin.keys > 0;
  const parents = js.block(B, new Float64Array(B));
  for (let b = 0; b < B; b++) {
    parents[b] = keyed ? b - 1 - parents[b] : parents[b] - 1;
    if (parents[b] < -1 || parents[b] >= b) throw new ApcaFormatError(`JOINTS: bone ${b}'s parent ${parents[b]}, expected in [-1, ${b - 1}]`, at);
  }
  const pivots = js.block(3 * B, new Float64Array(3 * B));
  if (keyed) {
    for (let b = 0; b < B; b++) {
      if (parents[b] >= 0) for (let a = 0; a < 3; a++) pivots[3 * b + a] += pivots[3 * parents[b] + a];
    }
  }
  // tree 2: hinge frames A_b = R(l(h · rot)) (§5.3); the rotation codes are turns in them.
  const A = tree === 2 ? new Float64Array(9 * B) : null;
  if (A) {
    let h = js.block((keyed ? 2 : 3) * B, new Float64Array((keyed ? 2 : 3) * B));
    if (keyed) {
      const yz = h;
      h = new Float64Array(3 * B);
      for (let b = 0; b < B; b++) [h[3 * b + 1], h[3 * b + 2]] = [yz[2 * b], yz[2 * b + 1]];
    }
    for (let b = 0; b < B; b++) {
      const hx = h[3 * b] * rot;
      const hy = h[3 * b + 1] * rot;
      const hz = h[3 * b + 2] * rot;
      const n = hx * hx + hy * hy + hz * hz;
      const e = 1 + n;
      rotation((1 - n) / e, (2 * hx) / e, (2 * hy) / e, (2 * hz) / e, A, 9 * b);
    }
  }
  // With skin.keys (1.6, §5.4) the codes are those of the n key frames, residuals one block
  // per component; they are interpolated to every frame below.
  const keys = keyFrames(F, keyed ? head.skin.keys : 1);
  const n = keys.length;
  let g = new Float64Array(n * B * 3);
  let d = new Float64Array(n * B * 3);
  g.set(js.block(3 * B, new Float64Array(3 * B)), 0);
  d.set(js.block(3 * B, new Float64Array(3 * B)), 0);
  for (const track of [g, d]) {
    const parts = keyed ? [0, 1, 2].map(() => js.block(B * (n - 1), new Float64Array(B * (n - 1)))) : null;
    const r = keyed ? null : js.block(3 * B * (n - 1), new Float64Array(3 * B * (n - 1)));
    for (let i = 0; i < 3 * B; i++) {
      const x = new Float64Array(n);
      x[0] = track[i];
      for (let t = 1; t < n; t++) x[t] = keyed ? parts[i % 3][B * (t - 1) + Math.floor(i / 3)] : r[3 * B * (t - 1) + i];
      untime(x, order);
      for (let t = 0; t < n; t++) track[3 * B * t + i] = x[t];
    }
  }
  js.finish();
  if (keyed) {
    g = interpolateKeys(g, keys, F, 3 * B);
    d = interpolateKeys(d, keys, F, 3 * B);
  }
  const c = new Float64Array(3 * B);
  for (let i = 0; i < 3 * B; i++) c[i] = pivots[i] * trans;
  const rotations = new Float64Array(F * B * 4);
  const R = new Float64Array(F * B * 9);
  const where = new Float64Array(F * B * 3);
  const translations = new Float64Array(F * B * 3);
  const l = new Float64Array(4);
  for (let t = 0; t < F; t++) {
    for (let b = 0; b < B; b++) {
      const i = t * B + b;
      let px = g[3 * i] * rot;
      let py = g[3 * i + 1] * rot;
      let pz = g[3 * i + 2] * rot;
      if (A) {
        const o = 9 * b;
        [px, py, pz] = [0, 3, 6].map((r) => A[o + r] * px + A[o + r + 1] * py + A[o + r + 2] * pz);
      }
      const n = px * px + py * py + pz * pz;
      const e = 1 + n;
      l[0] = (1 - n) / e;
      l[1] = (2 * px) / e;
      l[2] = (2 * py) / e;
      l[3] = (2 * pz) / e;
      const p = parents[b];
      if (p < 0) {
        rotations.set(l, 4 * i);
        for (let a = 0; a < 3; a++) where[3 * i + a] = c[3 * b + a] + d[3 * i + a] * trans;
      } else {
        const ip = t * B + p;
        quaternionProduct(rotations, 4 * ip, l, 0, rotations, 4 * i);
        const v = [0, 1, 2].map((a) => (c[3 * b + a] - c[3 * p + a]) + d[3 * i + a] * trans);
        for (let a = 0; a < 3; a++) {
          const turned = R[9 * ip + 3 * a] * v[0] + R[9 * ip + 3 * a + 1] * v[1] + R[9 * ip + 3 * a + 2] * v[2];
          where[3 * i + a] = where[3 * ip + a] + turned;
        }
      }
      rotation(rotations[4 * i], rotations[4 * i + 1], rotations[4 * i + 2], rotations[4 * i + 3], R, 9 * i);
      for (let a = 0; a < 3; a++) {
        const turned = R[9 * i + 3 * a] * c[3 * b] + R[9 * i + 3 * a + 1] * c[3 * b + 1] + R[9 * i + 3 * a + 2] * c[3 * b + 2];
        translations[3 * i + a] = where[3 * i + a] - turned;
      }
    }
  }
  return { B, K, q, order, indices, weights, rotations, translations, R, parents: Int32Array.from(parents), pivots: c };
}

/** Skinned frames [start, end) (§5.2): Y_t, the skin and A_t in binary64, rounded once. */
function framesSkinned(model, start, end) {
  const { V, k, mean, bases, coeffs, affineTrack: A, skin } = model;
  const { B, K, indices, weights, translations, R } = skin;
  const out = new Float32Array((end - start) * V * 3);
  const y = new Float64Array(3);
  const s = new Float64Array(3);
  for (let t = start; t < end; t++) {
    for (let v = 0; v < V; v++) {
      for (let a = 0; a < 3; a++) {
        let acc = mean[3 * v + a];
        for (let i = 0; i < k[a]; i++) acc += coeffs[a][t * k[a] + i] * bases[a][i * V + v];
        y[a] = acc;
      }
      s.fill(0);
      for (let j = 0; j < K; j++) {
        const w = weights[v * K + j];
        const i = t * B + indices[v * K + j];
        for (let a = 0; a < 3; a++) {
          const r = 9 * i + 3 * a;
          s[a] += w * (R[r] * y[0] + R[r + 1] * y[1] + R[r + 2] * y[2] + translations[3 * i + a]);
        }
      }
      const o = ((t - start) * V + v) * 3;
      for (let a = 0; a < 3; a++) {
        out[o + a] = A ? A[12 * t + 3 * a] * s[0] + A[12 * t + 3 * a + 1] * s[1] + A[12 * t + 3 * a + 2] * s[2] + A[12 * t + 9 + a] : s[a];
      }
    }
  }
  return out;
}

// ---------------------------------------------------------------------------------------------
// The decoder

/** The decoded-size bound of §9.1 per present stream, checked before any stream is decoded. */
function checkDecodedSizes(head, byType) {
  const kSum = head.k[0] + head.k[1] + head.k[2];
  const codes = {
    [CHUNK.MEAN]: 3 * head.V,
    [CHUNK.BASES]: kSum * head.V + (head.entropy >= 2 ? 2 * kSum : 0),
    [CHUNK.COEFFS]: head.F * kSum,
  };
  if (head.affine) codes[CHUNK.AFFINE] = 12 * head.F;
  if (byType.has(CHUNK.FACES)) codes[CHUNK.FACES] = 3 * head.T;
  if (head.skin) {
    codes[CHUNK.SKIN] = (2 * head.skin.K - 1) * head.V;
    const { B } = head.skin;
    const n = head.skin.keys ? keyFrames(head.F, head.skin.keys).length : head.F; // §5.4: keys only
    const hinge = head.skin.tree === 2 ? (head.skin.keys ? 2 : 3) : 0; // 1.6: y and z alone
    codes[CHUNK.JOINTS] = head.skin.tree ? (4 + hinge) * B + 6 * n * B : 3 * B + 7 * head.F * B;
  }
  for (const [type, n] of Object.entries(codes)) {
    const ch = byType.get(Number(type));
    const bound = 65536 * ch.length + 1048576;
    if (4 * n > bound) {
      throw new ApcaFormatError(
        `${CHUNK_NAME[type]}: HEAD promises a decoded size of ${4 * n} bytes, above the bound ${bound} (§9.1)`,
        ch.start,
      );
    }
  }
}

/**
 * Decodes the model of an .apca file (everything but the frames).
 * Returns {F, V, T, k, fps, affine, entropy, predict, version, head, meta, faces, mean,
 * bases: [Float64Array k_a·V] ×3, coeffs: [Float64Array F·k_a] ×3, affine: Float64Array F·12
 * | null, bytes (file size), bpvf}.
 */
export function decodeModel(bytes) {
  const { major, minor, chunks } = readContainer(bytes);
  const byType = new Map(chunks.filter((c) => c.type in CHUNK_NAME).map((c) => [c.type, c]));
  const headChunk = byType.get(CHUNK.HEAD);
  const head = readHead(readMsgpackWhole(bytes, headChunk.start, headChunk.start + headChunk.length, 'HEAD', true));
  const { F, V, T, k } = head;
  if (head.faces >= 2 && minor < 3) throw new ApcaFormatError(`HEAD: faces = ${head.faces} requires minor ≥ 3, the file is ${major}.${minor}`);
  if (head.faces === 4 && minor < 5) throw new ApcaFormatError(`HEAD: faces = 4 requires minor ≥ 5, the file is ${major}.${minor}`);
  for (const type of [CHUNK.MEAN, CHUNK.BASES, CHUNK.COEFFS]) {
    if (!byType.has(type)) throw new ApcaFormatError(`chunk ${CHUNK_NAME[type]} is missing`);
  }
  if (head.affine !== byType.has(CHUNK.AFFINE)) {
    throw new ApcaFormatError(`chunk AFFINE ${head.affine ? 'is missing' : 'present'} with HEAD.affine ${head.affine}`);
  }
  if (T > 0 && !byType.has(CHUNK.FACES)) {
    throw new ApcaFormatError(`chunk FACES is missing with HEAD.T = ${T}`);
  }
  for (const type of [CHUNK.SKIN, CHUNK.JOINTS]) {
    if (!!head.skin !== byType.has(type)) {
      throw new ApcaFormatError(`chunk ${CHUNK_NAME[type]} ${head.skin ? 'is missing' : 'present'} with${head.skin ? '' : 'out'} HEAD.skin`);
    }
  }
  if (head.skin && minor < 4) throw new ApcaFormatError(`HEAD: skin requires minor ≥ 4, the file is ${major}.${minor}`);
  if (head.skin && head.skin.tree && minor < 5) throw new ApcaFormatError(`HEAD: skin.tree requires minor ≥ 5, the file is ${major}.${minor}`);
  if (head.skin && head.skin.keys && minor < 6) throw new ApcaFormatError(`HEAD: skin.keys requires minor ≥ 6, the file is ${major}.${minor}`);
  for (const type of [CHUNK.HEAD, CHUNK.MEAN, CHUNK.BASES, CHUNK.COEFFS, CHUNK.AFFINE, CHUNK.SKIN, CHUNK.JOINTS]) {
    const ch = byType.get(type);
    if (ch && !(ch.flags & 1)) throw new ApcaFormatError(`chunk ${CHUNK_NAME[type]}: required flag clear`, ch.start);
  }
  if (head.predict === 1 && !(byType.get(CHUNK.FACES).flags & 1)) {
    throw new ApcaFormatError('chunk FACES: required flag clear with HEAD.predict = 1', byType.get(CHUNK.FACES).start);
  }
  checkDecodedSizes(head, byType);
  const span = (type) => {
    const c = byType.get(type);
    return [c.start, c.start + c.length];
  };

  let faces = null;
  if (T === 0 && byType.has(CHUNK.FACES)) {
    zstdPlanes(bytes, ...span(CHUNK.FACES), 0, 'FACES'); // MAY be present, then with 0 codes (§3)
  } else if (T > 0 && head.faces === 4) {
    faces = decodeSweep(bytes, ...span(CHUNK.FACES), T, V);
  } else if (T > 0 && head.faces >= 2) {
    faces = decodeTraversal(bytes, ...span(CHUNK.FACES), T, V, head.faces);
  } else if (T > 0) {
    const codes = zstdPlanes(bytes, ...span(CHUNK.FACES), 3 * T, 'FACES');
    faces = new Uint32Array(3 * T);
    if (head.entropy >= 2) {
      let a = 0;
      for (let t = 0; t < T; t++) {
        a += codes[3 * t];
        const b = a + codes[3 * t + 1];
        const c = b + codes[3 * t + 2];
        for (const [j, x] of [a, b, c].entries()) {
          if (x < 0 || x >= V) throw new ApcaFormatError(`FACES: triangle ${t} has vertex index ${x}, expected in [0, ${V})`);
          faces[3 * t + j] = x;
        }
      }
    } else {
      for (let i = 0; i < 3 * T; i++) {
        if (codes[i] < 0 || codes[i] >= V) {
          throw new ApcaFormatError(`FACES: vertex index ${codes[i]} at position ${i}, expected in [0, ${V})`);
        }
        faces[i] = codes[i];
      }
    }
    checkFaces(faces, V);
  }

  const st = head.steps;
  let meanCodes, basesCodes, basesSteps, coeffCodes, affineCodes = null;
  if (head.entropy === 1) {
    meanCodes = cumsumRows(zstdPlanes(bytes, ...span(CHUNK.MEAN), 3 * V, 'MEAN'), V, 3, 'MEAN');
    const kSum = k[0] + k[1] + k[2];
    const b = zstdPlanes(bytes, ...span(CHUNK.BASES), kSum * V, 'BASES');
    basesCodes = [];
    basesSteps = [];
    let off = 0;
    for (let a = 0; a < 3; a++) {
      basesCodes.push(b.subarray(off, off + k[a] * V));
      basesSteps.push(new Float64Array(k[a]).fill(st.bases[a]));
      off += k[a] * V;
    }
    const c = cumsumRows(zstdPlanes(bytes, ...span(CHUNK.COEFFS), F * kSum, 'COEFFS'), F, kSum, 'COEFFS');
    coeffCodes = [0, 1, 2].map((a) => {
      const out = new Float64Array(F * k[a]);
      const o = a === 0 ? 0 : a === 1 ? k[0] : k[0] + k[1];
      for (let t = 0; t < F; t++) for (let i = 0; i < k[a]; i++) out[t * k[a] + i] = c[t * kSum + o + i];
      return out;
    });
    if (head.affine) affineCodes = cumsumRows(zstdPlanes(bytes, ...span(CHUNK.AFFINE), 12 * F, 'AFFINE'), F, 12, 'AFFINE');
  } else {
    const signed = head.entropy === 3;
    const lv = head.predict === 1 ? meshLevels(V, faces) : null;
    const ms = new BlockStream(bytes, ...span(CHUNK.MEAN), 'MEAN', signed);
    meanCodes = decodeMeanAns(ms, head, lv, 'MEAN');
    ms.finish();
    const morton = head.predict === 0 ? mortonOrder(meanCodes, V) : null;
    const bs = new BlockStream(bytes, ...span(CHUNK.BASES), 'BASES', signed);
    const axes = decodeBasesAns(bs, head, lv, morton, 'BASES');
    bs.finish();
    basesCodes = axes.map((x) => x.codes);
    basesSteps = axes.map((x, a) => Float64Array.from(x.exps, (e) => st.bases[a] * pow2Eighths(e)));
    const cs = new BlockStream(bytes, ...span(CHUNK.COEFFS), 'COEFFS', signed);
    coeffCodes = decodeColumnsAns(cs, F, k, 'COEFFS');
    cs.finish();
    if (head.affine) {
      const as = new BlockStream(bytes, ...span(CHUNK.AFFINE), 'AFFINE', signed);
      affineCodes = decodeAffineAns(as, F);
      as.finish();
    }
  }
  const skin = head.skin ? decodeSkin(bytes, span, head) : null;

  // Dequantisation (§5, §5.1), binary64.
  const mean = scaled(meanCodes, st.mean, 3 * V);
  const bases = [0, 1, 2].map((a) => {
    const out = new Float64Array(k[a] * V);
    for (let i = 0; i < k[a]; i++) scaledRow(basesCodes[a], basesSteps[a][i], V, out, i * V);
    return out;
  });
  const coeffs = [0, 1, 2].map((a) => scaled(coeffCodes[a], st.coeffs[a], coeffCodes[a].length));
  let affine = null;
  if (head.affine) {
    affine = new Float64Array(12 * F);
    for (let t = 0; t < F; t++) {
      for (let c = 0; c < 12; c++) {
        const q = affineCodes[12 * t + c];
        if (c < 9) {
          const id = head.entropy >= 2 && c % 4 === 0 ? 1 : 0;
          affine[12 * t + c] = id + q * st.lin;
        } else {
          affine[12 * t + c] = q * st.trans;
        }
      }
    }
  }
  let meta = null;
  const metaChunk = byType.get(CHUNK.META);
  if (metaChunk) {
    meta = readMsgpackWhole(bytes, metaChunk.start, metaChunk.start + metaChunk.length, 'META');
    if (!(meta instanceof Map)) throw new ApcaFormatError('META: expected a msgpack map', metaChunk.start);
  }
  return {
    version: `${major}.${minor}`,
    F,
    V,
    T,
    k: k.slice(),
    fps: head.fps,
    affine: head.affine,
    entropy: head.entropy,
    predict: head.predict,
    head,
    meta,
    faces,
    mean,
    bases,
    coeffs,
    affineTrack: affine,
    skin,
    bytes: bytes.length,
    bpvf: (8 * bytes.length) / (F * V),
  };
}

// The reconstruction runs over blocks of 4 frames: per vertex, the dot products of its basis
// values (bases transposed to [V, k_a], contiguous) with 4 frames' coefficients accumulate in
// registers; the sum runs in basis order i = 0, 1, … from M (§5's formula, binary64).

function transposedBases(model) {
  if (!model._basesT) {
    const { V, k, bases } = model;
    model._basesT = bases.map((B, a) => {
      const ka = k[a];
      const t = new Float64Array(V * ka);
      for (let i = 0; i < ka; i++) for (let v = 0; v < V; v++) t[v * ka + i] = B[i * V + v];
      return t;
    });
  }
  return model._basesT;
}

/** Vertex v of the block's n frames from y[base + 4a + j], through the affine track if any. */
function writeVertex(out, o0, stride, v, y, base, n, A, affine) {
  for (let j = 0; j < n; j++) {
    const o = o0 + j * stride + 3 * v;
    const x0 = y[base + j];
    const x1 = y[base + 4 + j];
    const x2 = y[base + 8 + j];
    if (affine) {
      const q = 12 * j;
      out[o] = A[q] * x0 + A[q + 1] * x1 + A[q + 2] * x2 + A[q + 9];
      out[o + 1] = A[q + 3] * x0 + A[q + 4] * x1 + A[q + 5] * x2 + A[q + 10];
      out[o + 2] = A[q + 6] * x0 + A[q + 7] * x1 + A[q + 8] * x2 + A[q + 11];
    } else {
      out[o] = x0;
      out[o + 1] = x1;
      out[o + 2] = x2;
    }
  }
}

/**
 * Frames [start, end) of a decoded model as float32 [end − start, V, 3] (binary64, rounded once).
 * `kernel`: 'auto' (WebAssembly SIMD where the engine has it), 'wasm' or 'js'; the same bits.
 */
export function decodeFrames(model, start = 0, end = model.F, { kernel = 'auto' } = {}) {
  const { F, V, k, mean, bases, affineTrack } = model;
  if (!Number.isInteger(start) || !Number.isInteger(end) || start < 0 || end > F || start > end) {
    throw new RangeError(`decodeFrames: frames [${start}, ${end}) outside [0, ${F})`);
  }
  if (!['auto', 'wasm', 'js'].includes(kernel)) throw new TypeError(`decodeFrames: kernel = ${kernel}, expected 'auto', 'wasm' or 'js'`);
  let out;
  if (model.skin) {
    out = framesSkinned(model, start, end); // one kernel: the blocked ones know no skin
  } else if (kernel !== 'js') {
    if (model._wasm === undefined) model._wasm = wasmReconstructor(V, k, mean, bases);
    if (model._wasm) out = framesWasm(model, start, end);
    else if (kernel === 'wasm') throw new Error('decodeFrames: this engine has no WebAssembly SIMD');
  }
  out ??= framesJs(model, start, end);
  // A float32 is not finite iff its 8 exponent bits are all ones; adding 1 to that field then
  // carries into bit 31, so one OR over the words finds any (integer work, no branch per value).
  const bits = new Uint32Array(out.buffer, out.byteOffset, out.length);
  let carry = 0;
  for (let i = 0; i < bits.length; i++) carry |= (bits[i] & 0x7f800000) + 0x00800000;
  if (carry & 0x80000000) {
    const stride = V * 3;
    const i = out.findIndex((x) => !Number.isFinite(x));
    const t = start + Math.floor(i / stride);
    throw new ApcaFormatError(`frame ${t}: vertex ${Math.floor((i % stride) / 3)} overflows float32 (§5: an invalid file)`);
  }
  return out;
}

/** The block's 4 frames' affine matrices (identity without a track) into A (48 values). */
function blockAffine(A, affineTrack, t0, n) {
  for (let j = 0; j < 4; j++) {
    for (let e = 0; e < 12; e++) {
      A[12 * j + e] = affineTrack && j < n ? affineTrack[12 * (t0 + j) + e] : e % 4 === 0 && e < 9 ? 1 : 0;
    }
  }
}

function framesWasm(model, start, end) {
  const { V, k, coeffs, affineTrack } = model;
  const R = model._wasm;
  const out = new Float32Array((end - start) * V * 3);
  const A = new Float64Array(48);
  const stride = V * 3;
  const Vp = R.Vp;
  for (let t0 = start; t0 < end; t0 += 4) {
    const n = Math.min(4, end - t0);
    for (let a = 0; a < 3; a++) {
      const ka = k[a];
      const C = coeffs[a];
      const c = R.c[a];
      for (let i = 0; i < ka; i++) for (let j = 0; j < 4; j++) c[4 * i + j] = j < n ? C[(t0 + j) * ka + i] : 0;
      R.run(a);
    }
    blockAffine(A, affineTrack, t0, n);
    const [yx, yy, yz] = R.y;
    for (let j = 0; j < n; j++) {
      const o = (t0 - start + j) * stride;
      const yo = j * Vp;
      if (affineTrack) {
        const q = 12 * j;
        const [a0, a1, a2, a3, a4, a5, a6, a7, a8, u0, u1, u2] = A.subarray(q, q + 12);
        for (let v = 0, w = o; v < V; v++, w += 3) {
          const x0 = yx[yo + v];
          const x1 = yy[yo + v];
          const x2 = yz[yo + v];
          out[w] = a0 * x0 + a1 * x1 + a2 * x2 + u0;
          out[w + 1] = a3 * x0 + a4 * x1 + a5 * x2 + u1;
          out[w + 2] = a6 * x0 + a7 * x1 + a8 * x2 + u2;
        }
      } else {
        for (let v = 0, w = o; v < V; v++, w += 3) {
          out[w] = yx[yo + v];
          out[w + 1] = yy[yo + v];
          out[w + 2] = yz[yo + v];
        }
      }
    }
  }
  return out;
}

function framesJs(model, start, end) {
  const { V, k, mean, coeffs, affineTrack } = model;
  const BT = transposedBases(model);
  const out = new Float32Array((end - start) * V * 3);
  const cb = [0, 1, 2].map((a) => new Float64Array(4 * k[a]));
  const y = new Float64Array(24); // y[12u + 4a + j]: vertex v + u, axis a, frame t0 + j
  const A = new Float64Array(48); // 4 frames' affine, identity when there is no track
  const stride = V * 3;
  for (let t0 = start; t0 < end; t0 += 4) {
    const n = Math.min(4, end - t0);
    for (let a = 0; a < 3; a++) {
      const ka = k[a];
      const C = coeffs[a];
      const c = cb[a];
      for (let i = 0; i < ka; i++) for (let j = 0; j < 4; j++) c[4 * i + j] = j < n ? C[(t0 + j) * ka + i] : 0;
    }
    blockAffine(A, affineTrack, t0, n);
    const o0 = (t0 - start) * stride;
    let v = 0;
    for (; v + 2 <= V; v += 2) {
      // Two vertices × four frames: 8 accumulators share each basis and coefficient load.
      for (let a = 0; a < 3; a++) {
        const ka = k[a];
        const B = BT[a];
        const c = cb[a];
        const m = mean[3 * v + a];
        const mm = mean[3 * v + 3 + a];
        let y0 = m;
        let y1 = m;
        let y2 = m;
        let y3 = m;
        let z0 = mm;
        let z1 = mm;
        let z2 = mm;
        let z3 = mm;
        const off = v * ka;
        const off2 = off + ka;
        for (let i = 0; i < ka; i++) {
          const b = B[off + i];
          const d = B[off2 + i];
          const c0 = c[4 * i];
          const c1 = c[4 * i + 1];
          const c2 = c[4 * i + 2];
          const c3 = c[4 * i + 3];
          y0 += c0 * b;
          y1 += c1 * b;
          y2 += c2 * b;
          y3 += c3 * b;
          z0 += c0 * d;
          z1 += c1 * d;
          z2 += c2 * d;
          z3 += c3 * d;
        }
        y[4 * a] = y0;
        y[4 * a + 1] = y1;
        y[4 * a + 2] = y2;
        y[4 * a + 3] = y3;
        y[12 + 4 * a] = z0;
        y[12 + 4 * a + 1] = z1;
        y[12 + 4 * a + 2] = z2;
        y[12 + 4 * a + 3] = z3;
      }
      writeVertex(out, o0, stride, v, y, 0, n, A, affineTrack !== null);
      writeVertex(out, o0, stride, v + 1, y, 12, n, A, affineTrack !== null);
    }
    for (; v < V; v++) {
      for (let a = 0; a < 3; a++) {
        const ka = k[a];
        const B = BT[a];
        const c = cb[a];
        const m = mean[3 * v + a];
        let y0 = m;
        let y1 = m;
        let y2 = m;
        let y3 = m;
        const off = v * ka;
        for (let i = 0; i < ka; i++) {
          const b = B[off + i];
          y0 += c[4 * i] * b;
          y1 += c[4 * i + 1] * b;
          y2 += c[4 * i + 2] * b;
          y3 += c[4 * i + 3] * b;
        }
        y[4 * a] = y0;
        y[4 * a + 1] = y1;
        y[4 * a + 2] = y2;
        y[4 * a + 3] = y3;
      }
      writeVertex(out, o0, stride, v, y, 0, n, A, affineTrack !== null);
    }
  }
  return out;
}

/**
 * Decodes a whole .apca file: {frames: Float32Array F·V·3, F, V, T, faces: Uint32Array | null,
 * fps, meta, bpvf, model}. Throws ApcaFormatError / ApcaVersionError on a bad file.
 */
export function decode(bytes, { start = 0, end } = {}) {
  const model = decodeModel(bytes);
  const frames = decodeFrames(model, start, end ?? model.F);
  return {
    frames,
    F: model.F,
    V: model.V,
    T: model.T,
    faces: model.faces,
    fps: model.fps,
    meta: model.meta,
    bpvf: model.bpvf,
    version: model.version,
    model,
  };
}
