// A reader of NumPy .npz archives (a zip of .npy files, stored or deflated), for the viewer's
// uncompressed reference and the tests; works in browsers and Node (DecompressionStream).

const DTYPES = {
  '<f4': Float32Array,
  '<f8': Float64Array,
  '<i2': Int16Array,
  '<i4': Int32Array,
  '<i8': BigInt64Array,
  '<u2': Uint16Array,
  '<u4': Uint32Array,
  '|u1': Uint8Array,
  '|i1': Int8Array,
};

/** Parses one .npy file (a Uint8Array): {data (typed array, C order; int64 as Float64Array), shape}. */
export function readNpy(buf) {
  const magic = String.fromCharCode(...buf.subarray(1, 6));
  if (buf[0] !== 0x93 || magic !== 'NUMPY') throw new Error('not a .npy file');
  const dv = new DataView(buf.buffer, buf.byteOffset, buf.byteLength);
  const major = buf[6];
  const hlen = major === 1 ? dv.getUint16(8, true) : dv.getUint32(8, true);
  const hstart = major === 1 ? 10 : 12;
  const header = new TextDecoder('latin1').decode(buf.subarray(hstart, hstart + hlen));
  const descr = /'descr':\s*'([^']+)'/.exec(header)?.[1];
  if (/'fortran_order':\s*True/.test(header)) throw new Error('.npy: Fortran-order arrays are not supported');
  const shapeText = /'shape':\s*\(([^)]*)\)/.exec(header)?.[1] ?? '';
  const shape = shapeText.split(',').map((s) => s.trim()).filter(Boolean).map(Number);
  const Type = DTYPES[descr];
  if (!Type) throw new Error(`.npy: dtype ${descr} not supported`);
  const n = shape.reduce((a, b) => a * b, 1);
  const start = hstart + hlen;
  const nbytes = n * Type.BYTES_PER_ELEMENT;
  if (start + nbytes > buf.length) throw new Error('.npy: truncated data');
  const copy = buf.slice(start, start + nbytes); // aligned
  const data = new Type(copy.buffer, 0, n);
  return { data: Type === BigInt64Array ? Float64Array.from(data, Number) : data, shape };
}

async function inflateRaw(bytes) {
  const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream('deflate-raw'));
  return new Uint8Array(await new Response(stream).arrayBuffer());
}

/** Reads every array of an .npz (a Uint8Array) into {name: {data, shape}}. */
export async function readNpz(bytes) {
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const out = {};
  let pos = 0;
  while (pos + 30 <= bytes.length && dv.getUint32(pos, true) === 0x04034b50) {
    const flags = dv.getUint16(pos + 6, true);
    const method = dv.getUint16(pos + 8, true);
    let csize = dv.getUint32(pos + 18, true);
    const nlen = dv.getUint16(pos + 26, true);
    const xlen = dv.getUint16(pos + 28, true);
    const name = new TextDecoder().decode(bytes.subarray(pos + 30, pos + 30 + nlen));
    const extra = pos + 30 + nlen;
    if (csize === 0xffffffff) {
      // zip64 extra field (id 1): uncompressed size, then compressed size.
      for (let e = extra; e + 4 <= extra + xlen; ) {
        const id = dv.getUint16(e, true);
        const len = dv.getUint16(e + 2, true);
        if (id === 1) csize = Number(dv.getBigUint64(e + 12, true));
        e += 4 + len;
      }
    }
    if (flags & 8) throw new Error(`.npz member ${name}: streamed zip entries are not supported`);
    const dstart = extra + xlen;
    const raw = bytes.subarray(dstart, dstart + csize);
    let file;
    if (method === 0) file = raw;
    else if (method === 8) file = await inflateRaw(raw);
    else throw new Error(`.npz member ${name}: compression method ${method} not supported`);
    out[name.replace(/\.npy$/, '')] = readNpy(file);
    pos = dstart + csize;
  }
  if (!Object.keys(out).length) throw new Error('not an .npz archive');
  return out;
}
