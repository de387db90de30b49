// Test helpers: the vectors on disk, a msgpack writer and a container packer to build damaged
// files with valid CRCs (so that the decoder's later checks are the ones exercised).

import { readFileSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';

import { crc32, readMsgpackWhole } from '../src/bytes.mjs';
import { readContainer } from '../src/apca.mjs';
import { readNpz } from '../src/npz.mjs';

export const VECTORS = join(dirname(fileURLToPath(import.meta.url)), '..', '..', '..', 'spec', 'vectors');

export function vectorIndex() {
  return JSON.parse(readFileSync(join(VECTORS, 'vectors.json'), 'utf8'));
}

export function vectorBytes(name) {
  return new Uint8Array(readFileSync(join(VECTORS, `${name}.apca`)));
}

export function vectorNpz(name) {
  return readNpz(new Uint8Array(readFileSync(join(VECTORS, `${name}.npz`))));
}

/**
 * MessagePack encoding of JS values (Map/object → map, Array → array, an integer number → int,
 * another number or a Number object → float64).
 */
export function msgpack(value) {
  const out = [];
  const u8 = (...b) => out.push(...b);
  const be = (v, n) => {
    for (let i = n - 1; i >= 0; i--) out.push(Math.floor(v / 2 ** (8 * i)) & 0xff);
  };
  const enc = (v) => {
    if (v === null || v === undefined) u8(0xc0);
    else if (v === true) u8(0xc3);
    else if (v === false) u8(0xc2);
    else if (v instanceof Number) {
      const buf = new DataView(new ArrayBuffer(8));
      buf.setFloat64(0, v.valueOf());
      u8(0xcb, ...new Uint8Array(buf.buffer));
    }
    else if (typeof v === 'number' && Number.isInteger(v) && !Object.is(v, -0) && Math.abs(v) < 2 ** 53) {
      if (v >= 0 && v < 128) u8(v);
      else if (v < 0 && v >= -32) u8(v + 256);
      else if (v >= 0) {
        u8(0xcf);
        be(v, 8);
      } else {
        const buf = new DataView(new ArrayBuffer(8));
        buf.setBigInt64(0, BigInt(v));
        u8(0xd3, ...new Uint8Array(buf.buffer));
      }
    } else if (typeof v === 'number') {
      const buf = new DataView(new ArrayBuffer(8));
      buf.setFloat64(0, v);
      u8(0xcb, ...new Uint8Array(buf.buffer));
    } else if (typeof v === 'string') {
      const b = new TextEncoder().encode(v);
      u8(0xdb);
      be(b.length, 4);
      u8(...b);
    } else if (Array.isArray(v)) {
      u8(0xdd);
      be(v.length, 4);
      v.forEach(enc);
    } else {
      const entries = v instanceof Map ? [...v.entries()] : Object.entries(v);
      u8(0xdf);
      be(entries.length, 4);
      for (const [k, x] of entries) {
        enc(k);
        enc(x);
      }
    }
  };
  enc(value);
  return Uint8Array.from(out);
}

/** The chunks of a file: [{type, flags, payload}]. */
export function unpack(bytes) {
  return readContainer(bytes).chunks.map((c) => ({
    type: c.type,
    flags: c.flags,
    payload: bytes.slice(c.start, c.start + c.length),
  }));
}

/** A file from chunks, with the right lengths and CRCs (§2), minor version `minor`. */
export function pack(chunks, { major = 1, minor = 2 } = {}) {
  const table = msgpack(chunks.map((c) => [c.type, c.flags, c.payload.length, crc32(c.payload)]));
  const total = 20 + table.length + chunks.reduce((s, c) => s + c.payload.length, 0);
  const out = new Uint8Array(total);
  const dv = new DataView(out.buffer);
  out.set([0x41, 0x50, 0x43, 0x41, major, minor, 0, 0]);
  dv.setUint32(8, total, true);
  dv.setUint32(12, table.length, true);
  out.set(table, 20);
  dv.setUint32(16, crc32(out.subarray(20, 20 + table.length), 0, table.length, crc32(out, 0, 16)), true);
  let pos = 20 + table.length;
  for (const c of chunks) {
    out.set(c.payload, pos);
    pos += c.payload.length;
  }
  return out;
}

/** The HEAD map of a file, floats boxed (Number objects) so that they are written back as floats. */
export function headOf(bytes) {
  const head = unpack(bytes)[0];
  return readMsgpackWhole(head.payload, 0, head.payload.length, 'HEAD', true);
}

/** The file with its HEAD map edited by `edit(map)`. */
export function withHead(bytes, edit) {
  const chunks = unpack(bytes);
  const map = headOf(bytes);
  edit(map);
  chunks[0] = { ...chunks[0], payload: msgpack(map) };
  return pack(chunks, { minor: bytes[5] });
}

/** The file with chunk `type`'s payload replaced by `f(payload)`. */
export function withPayload(bytes, type, f) {
  const chunks = unpack(bytes).map((c) => (c.type === type ? { ...c, payload: f(c.payload) } : c));
  return pack(chunks, { minor: bytes[5] });
}

/** max |a − b| over the arrays, divided by the bounding-box diagonal of `ref` ([n, 3] rows). */
export function errorOverDiagonal(a, ref) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < ref.length; i++) {
    const c = i % 3;
    if (ref[i] < lo[c]) lo[c] = ref[i];
    if (ref[i] > hi[c]) hi[c] = ref[i];
  }
  const diag = Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
  let m = 0;
  for (let i = 0; i < ref.length; i++) m = Math.max(m, Math.abs(a[i] - ref[i]));
  return m / diag;
}
