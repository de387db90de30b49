// The reconstruction's inner product as a WebAssembly SIMD function (f64x2: four vertices as
// two lane pairs), assembled here at load time from its instruction bytes: no build step, no
// file. f64x2.mul then f64x2.add round like the scalar binary64 code (no fused multiply-add), so
// the frames are the same bits as the JavaScript kernel's.
// Returns null where the engine lacks WebAssembly SIMD; the caller then uses the JavaScript kernel.
//
// kernel(bp, c, ka, mp, y, nquads, ystride): for each vertex quad q < nquads, half h < 2 and
// frame j < 4,
//   y[j·ystride + 32q + 16h] (f64x2) = mp[32q + 16h] + Σ_{i<ka} c[32i + 8j] · bp[32(q·ka + i) + 16h]
// (byte offsets; bp holds quads' bases interleaved [q][i][4], c the 4 frames' coefficients
// [i][4], mp the quads' mean values), summed in order i = 0, 1, …. Four vertices per step load
// each coefficient once for two lane pairs: 8 accumulators, 6 loads per 16 flops.

function uleb(n) {
  const out = [];
  do {
    let b = n & 0x7f;
    n >>>= 7;
    if (n) b |= 0x80;
    out.push(b);
  } while (n);
  return out;
}

function sleb(n) {
  const out = [];
  for (;;) {
    const b = n & 0x7f;
    n >>= 7;
    if ((n === 0 && !(b & 0x40)) || (n === -1 && b & 0x40)) {
      out.push(b);
      return out;
    }
    out.push(b | 0x80);
  }
}

const section = (id, bytes) => [id, ...uleb(bytes.length), ...bytes];
const vec = (items) => [...uleb(items.length), ...items.flat()];

// Opcodes.
const I32 = 0x7f;
const V128 = 0x7b;
const get = (i) => [0x20, ...uleb(i)];
const set = (i) => [0x21, ...uleb(i)];
const i32c = (n) => [0x41, ...sleb(n)];
const ADD = [0x6a];
const MUL = [0x6c];
const LT_U = [0x49];
const simd = (op, ...imm) => [0xfd, ...uleb(op), ...imm];
const memarg = (offset) => [...uleb(3), ...uleb(offset)]; // align 2^3 (a hint)
const v128load = (offset = 0) => simd(0x00, ...memarg(offset));
const v128store = (offset = 0) => simd(0x0b, ...memarg(offset));
const splat64 = (offset) => simd(0x0a, ...memarg(offset)); // v128.load64_splat
const F64X2_ADD = simd(0xf0);
const F64X2_MUL = simd(0xf2);

function kernelBody() {
  // params: 0 bp, 1 c, 2 ka, 3 mp, 4 y, 5 nquads, 6 ystride; i32 locals: 7 q, 8 i, 9 ptr, 10 cp,
  // 11 yp; v128 locals: 12-13 m (two halves), 14-21 acc (frame j, half h at 14 + 2j + h),
  // 22-23 b (two halves), 24 the splatted coefficient
  const [bp, c, ka, mp, y, nquads, ystride, q, i, ptr, cp, yp, m, acc, b, sc] = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 14, 22, 24];
  const code = [
    // if nquads == 0 return
    ...get(nquads), 0x45, 0x04, 0x40, 0x0f, 0x0b,
    ...i32c(0), ...set(q),
    ...get(bp), ...set(ptr),
    0x03, 0x40, // loop $quads
    ...get(mp), ...get(q), ...i32c(32), ...MUL, ...ADD, 0x22, ...uleb(yp), // yp = mp + 32q (scratch)
    ...v128load(), ...set(m),
    ...get(yp), ...v128load(16), ...set(m + 1),
  ];
  for (let j = 0; j < 4; j++) code.push(...get(m), ...set(acc + 2 * j), ...get(m + 1), ...set(acc + 2 * j + 1));
  code.push(
    ...get(c), ...set(cp),
    ...i32c(0), ...set(i),
    // block $rows { if ka == 0 br; loop $rows ... }
    0x02, 0x40,
    ...get(ka), 0x45, 0x0d, 0x00,
    0x03, 0x40,
    ...get(ptr), ...v128load(), ...set(b),
    ...get(ptr), ...v128load(16), ...set(b + 1),
  );
  for (let j = 0; j < 4; j++) {
    code.push(...get(cp), ...splat64(8 * j), ...set(sc));
    for (let h = 0; h < 2; h++) {
      const a = acc + 2 * j + h;
      code.push(...get(a), ...get(sc), ...get(b + h), ...F64X2_MUL, ...F64X2_ADD, ...set(a));
    }
  }
  code.push(
    ...get(ptr), ...i32c(32), ...ADD, ...set(ptr),
    ...get(cp), ...i32c(32), ...ADD, ...set(cp),
    ...get(i), ...i32c(1), ...ADD, 0x22, ...uleb(i), // local.tee i
    ...get(ka), ...LT_U, 0x0d, 0x00, // br_if $rows
    0x0b, // end loop
    0x0b, // end block
    // stores: y + 32q + 16h + j·ystride
    ...get(y), ...get(q), ...i32c(32), ...MUL, ...ADD, ...set(yp),
  );
  for (let j = 0; j < 4; j++) {
    code.push(...get(yp), ...get(acc + 2 * j), ...v128store());
    code.push(...get(yp), ...get(acc + 2 * j + 1), ...v128store(16));
    if (j < 3) code.push(...get(yp), ...get(ystride), ...ADD, ...set(yp));
  }
  code.push(
    ...get(q), ...i32c(1), ...ADD, 0x22, ...uleb(q),
    ...get(nquads), ...LT_U, 0x0d, 0x00, // br_if $quads
    0x0b, // end loop
    0x0b, // end function
  );
  const locals = vec([[...uleb(5), I32], [...uleb(13), V128]]);
  const body = [...locals, ...code];
  return [...uleb(body.length), ...body];
}

function moduleBytes() {
  const type = section(1, vec([[0x60, ...vec([[I32], [I32], [I32], [I32], [I32], [I32], [I32]]), 0x00]]));
  const imports = section(2, vec([[...vec([...'env'].map((ch) => ch.charCodeAt(0))), ...vec([...'mem'].map((ch) => ch.charCodeAt(0))), 0x02, 0x00, 0x01]]));
  const funcs = section(3, vec([[0x00]]));
  const exports = section(7, vec([[...vec([...'kernel'].map((ch) => ch.charCodeAt(0))), 0x00, 0x00]]));
  const code = section(10, vec([kernelBody()]));
  return Uint8Array.from([0x00, 0x61, 0x73, 0x6d, 0x01, 0x00, 0x00, 0x00, ...type, ...imports, ...funcs, ...exports, ...code]);
}

let compiled;

/** The compiled module, or null without WebAssembly SIMD. */
export function wasmModule() {
  if (compiled === undefined) {
    compiled = null;
    try {
      const bytes = moduleBytes();
      if (typeof WebAssembly === 'object' && WebAssembly.validate(bytes)) compiled = new WebAssembly.Module(bytes);
    } catch {
      compiled = null;
    }
  }
  return compiled;
}

/**
 * A reconstruction context for one model, its bases laid out in wasm memory as vertex quads:
 * {Vp, c[a], y[a], run(a)} (run(a) fills y[a] from c[a]), or null without WebAssembly SIMD.
 */
export function wasmReconstructor(V, k, mean, bases) {
  const mod = wasmModule();
  if (!mod) return null;
  const Vp = (V + 3) & ~3; // a multiple of 4: zero vertices pad the last quad
  const quads = Vp / 4;
  const kmax = Math.max(1, ...k);
  // Layout (bytes): per axis bp (Vp·k_a·8) and mp (Vp·8); then per axis c (4·kmax·8), y (4·Vp·8).
  let size = 0;
  const bpOff = [];
  const mpOff = [];
  for (let a = 0; a < 3; a++) {
    bpOff.push(size);
    size += Vp * k[a] * 8;
    mpOff.push(size);
    size += Vp * 8;
  }
  const cOff = [];
  const yOff = [];
  for (let a = 0; a < 3; a++) {
    cOff.push(size);
    size += 4 * kmax * 8;
    yOff.push(size);
    size += 4 * Vp * 8;
  }
  const pages = Math.ceil(size / 65536) + 1;
  if (pages > 32768) return null; // over 2 GiB: the JavaScript kernel instead
  const memory = new WebAssembly.Memory({ initial: pages });
  const { kernel } = new WebAssembly.Instance(mod, { env: { mem: memory } }).exports;
  const f64 = new Float64Array(memory.buffer);
  for (let a = 0; a < 3; a++) {
    const ka = k[a];
    const B = bases[a];
    const bp = bpOff[a] / 8;
    // Row by row: B is read in order (its rows are V apart), the quads written 4·k_a apart.
    for (let i = 0; i < ka; i++) {
      const row = i * V;
      const col = bp + 4 * i;
      for (let v = 0; v < V; v++) f64[col + (v >> 2) * ka * 4 + (v & 3)] = B[row + v];
    }
    const mp = mpOff[a] / 8;
    for (let v = 0; v < V; v++) f64[mp + v] = mean[3 * v + a];
  }
  return {
    Vp,
    // Per axis: c [i][4], the block's coefficients (filled by the caller), and y [4][Vp].
    c: cOff.map((o, a) => f64.subarray(o / 8, o / 8 + 4 * Math.max(1, k[a]))),
    y: yOff.map((o) => f64.subarray(o / 8, o / 8 + 4 * Vp)),
    run(a) {
      kernel(bpOff[a], cOff[a], k[a], mpOff[a], yOff[a], quads, Vp * 8);
    },
  };
}
