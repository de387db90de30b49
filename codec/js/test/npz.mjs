// A reader of NumPy .npz archives (zip of .npy files, stored or deflated) for the tests.

import { inflateRawSync } from 'node:zlib';

const DTYPES = {
  '<f4': Float32Array,
  '<f8': Float64Array,
  '<i4': Int32Array,
  '<i8': BigInt64Array,
  '<u4': Uint32Array,
  '|u1': Uint8Array,
};

/** Parses one .npy file: {data (typed array, C order), shape}. */
export function readNpy(buf) {
  if (buf[0] !== 0x93 || String.fromCharCode(...buf.subarray(1, 6)) !== 'NUMPY') throw new Error('not a .npy file');
  const major = buf[6];
  const hlen = major === 1 ? buf[8] | (buf[9] << 8) : buf.readUInt32LE(8);
  const hstart = major === 1 ? 10 : 12;
  const header = buf.subarray(hstart, hstart + hlen).toString('latin1');
  const descr = /'descr':\s*'([^']+)'/.exec(header)[1];
  const fortran = /'fortran_order':\s*True/.test(header);
  const shape = /'shape':\s*\(([^)]*)\)/.exec(header)[1].split(',').map((s) => s.trim()).filter(Boolean).map(Number);
  if (fortran) throw new Error('fortran-order arrays are not supported');
  const Type = DTYPES[descr];
  if (!Type) throw new Error(`dtype ${descr} not supported`);
  const start = hstart + hlen;
  const n = shape.reduce((a, b) => a * b, 1);
  const bytes = buf.subarray(start, start + n * Type.BYTES_PER_ELEMENT);
  const copy = new Uint8Array(bytes); // aligned
  const data = new Type(copy.buffer, 0, n);
  return { data: Type === BigInt64Array ? Float64Array.from(data, Number) : data, shape };
}

/** Reads every array of an .npz (a Buffer) into {name: {data, shape}}. */
export function readNpz(buf) {
  const out = {};
  let pos = 0;
  while (pos + 4 <= buf.length && buf.readUInt32LE(pos) === 0x04034b50) {
    const method = buf.readUInt16LE(pos + 8);
    let csize = buf.readUInt32LE(pos + 18);
    const nlen = buf.readUInt16LE(pos + 26);
    const xlen = buf.readUInt16LE(pos + 28);
    const name = buf.subarray(pos + 30, pos + 30 + nlen).toString('utf8');
    const extra = buf.subarray(pos + 30 + nlen, pos + 30 + nlen + xlen);
    if (csize === 0xffffffff) {
      // zip64 extra field: header id 1, then uncompressed and compressed sizes.
      for (let e = 0; e + 4 <= extra.length; ) {
        const id = extra.readUInt16LE(e);
        const len = extra.readUInt16LE(e + 2);
        if (id === 1) csize = Number(extra.readBigUInt64LE(e + 12));
        e += 4 + len;
      }
    }
    const dstart = pos + 30 + nlen + xlen;
    const raw = buf.subarray(dstart, dstart + csize);
    const file = method === 8 ? inflateRawSync(raw) : raw;
    out[name.replace(/\.npy$/, '')] = readNpy(Buffer.from(file));
    pos = dstart + csize;
  }
  return out;
}
