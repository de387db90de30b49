// Byte-level primitives of the .apca format (spec/apca.md §1): errors, CRC-32, LEB128 varints,
// zigzag, and a reader of the MessagePack subset the container uses.

/** Any problem with an .apca file. */
export class ApcaError extends Error {
  constructor(message) {
    super(message);
    this.name = 'ApcaError';
  }
}

/** A file that breaks the format; `offset` is the byte where the problem was found. */
export class ApcaFormatError extends ApcaError {
  constructor(message, offset = null) {
    super(offset === null ? message : `${message} (at byte ${offset})`);
    this.name = 'ApcaFormatError';
    this.offset = offset;
  }
}

/** A file of a major version this decoder does not implement (spec §8). */
export class ApcaVersionError extends ApcaError {
  constructor(message) {
    super(message);
    this.name = 'ApcaVersionError';
  }
}

const CRC_TABLE = (() => {
  const table = new Uint32Array(256);
  for (let n = 0; n < 256; n++) {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    table[n] = c >>> 0;
  }
  return table;
})();

/** CRC-32 (ISO-HDLC, zlib's crc32) of bytes[start, end), continuing from `crc`. */
export function crc32(bytes, start = 0, end = bytes.length, crc = 0) {
  let c = ~crc >>> 0;
  for (let i = start; i < end; i++) c = CRC_TABLE[(c ^ bytes[i]) & 0xff] ^ (c >>> 8);
  return ~c >>> 0;
}

/** A cursor over bytes[pos, end) that reads varints and fixed-width fields. */
export class Cursor {
  constructor(bytes, pos, end, what) {
    this.bytes = bytes;
    this.pos = pos;
    this.end = end;
    this.what = what;
  }

  need(n) {
    if (this.pos + n > this.end) {
      throw new ApcaFormatError(
        `${this.what}: expected ${n} more byte(s), only ${this.end - this.pos} left`,
        this.pos,
      );
    }
  }

  /** An unsigned LEB128 varint; at most 2^32 - 1 (the spec's codes and sizes are 32-bit). */
  varint() {
    let value = 0;
    let scale = 1;
    const start = this.pos;
    for (;;) {
      if (this.pos >= this.end) {
        throw new ApcaFormatError(`${this.what}: varint runs past the end`, start);
      }
      const b = this.bytes[this.pos++];
      value += (b & 0x7f) * scale;
      if (!(b & 0x80)) break;
      scale *= 128;
      if (scale > 2 ** 35) throw new ApcaFormatError(`${this.what}: varint longer than 6 bytes`, start);
    }
    if (value > 0xffffffff) {
      throw new ApcaFormatError(`${this.what}: varint ${value} above 2^32 - 1`, start);
    }
    return value;
  }

  /** A zigzag varint: a signed value in [-2^31, 2^31 - 1]. */
  zigzag() {
    return unzigzag(this.varint());
  }

  u24() {
    this.need(3);
    const b = this.bytes;
    const p = this.pos;
    this.pos += 3;
    return b[p] | (b[p + 1] << 8) | (b[p + 2] << 16);
  }
}

export function unzigzag(z) {
  // z < 2^32; z / 2 stays exact in binary64.
  return z % 2 === 0 ? z / 2 : -(z + 1) / 2;
}

const TEXT = new TextDecoder('utf-8', { fatal: true });

/**
 * Reads one MessagePack value at bytes[pos] (no extension types; bin is returned as a
 * Uint8Array view; maps as Map). Returns [value, nextPos]. Throws ApcaFormatError naming `what`.
 * With `boxFloats`, msgpack floats come back as Number objects so that a caller can tell 2.0
 * from the integer 2 (HEAD's steps must be floats, §4).
 */
export function readMsgpack(bytes, pos, end, what, depth = 0, boxFloats = false) {
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const need = (n) => {
    if (pos + n > end) throw new ApcaFormatError(`${what}: msgpack value runs past the end`, pos);
  };
  if (depth > 64) throw new ApcaFormatError(`${what}: msgpack nesting deeper than 64`, pos);
  need(1);
  const start = pos;
  const t = bytes[pos++];
  const str = (n) => {
    need(n);
    let s;
    try {
      s = TEXT.decode(bytes.subarray(pos, pos + n));
    } catch {
      throw new ApcaFormatError(`${what}: msgpack string is not UTF-8`, pos);
    }
    pos += n;
    return s;
  };
  const array = (n) => {
    const out = [];
    for (let i = 0; i < n; i++) {
      let v;
      [v, pos] = readMsgpack(bytes, pos, end, what, depth + 1, boxFloats);
      out.push(v);
    }
    return out;
  };
  const map = (n) => {
    const out = new Map();
    for (let i = 0; i < n; i++) {
      let k, v;
      const kpos = pos;
      [k, pos] = readMsgpack(bytes, pos, end, what, depth + 1, boxFloats);
      if (typeof k !== 'string') throw new ApcaFormatError(`${what}: msgpack map key is not a string`, kpos);
      [v, pos] = readMsgpack(bytes, pos, end, what, depth + 1, boxFloats);
      out.set(k, v);
    }
    return out;
  };
  const u = (n) => {
    need(n);
    let v;
    if (n === 1) v = view.getUint8(pos);
    else if (n === 2) v = view.getUint16(pos, false);
    else if (n === 4) v = view.getUint32(pos, false);
    else {
      const hi = view.getUint32(pos, false);
      const lo = view.getUint32(pos + 4, false);
      v = hi * 4294967296 + lo;
      if (hi >= 0x200000) throw new ApcaFormatError(`${what}: msgpack integer above 2^53`, start);
    }
    pos += n;
    return v;
  };
  const s = (n) => {
    need(n);
    let v;
    if (n === 1) v = view.getInt8(pos);
    else if (n === 2) v = view.getInt16(pos, false);
    else if (n === 4) v = view.getInt32(pos, false);
    else {
      const hi = view.getInt32(pos, false);
      const lo = view.getUint32(pos + 4, false);
      v = hi * 4294967296 + lo;
      if (!Number.isSafeInteger(v)) throw new ApcaFormatError(`${what}: msgpack integer beyond 2^53`, start);
    }
    pos += n;
    return v;
  };
  let value;
  if (t <= 0x7f) value = t;
  else if (t >= 0xe0) value = t - 256;
  else if ((t & 0xf0) === 0x80) value = map(t & 0x0f);
  else if ((t & 0xf0) === 0x90) value = array(t & 0x0f);
  else if ((t & 0xe0) === 0xa0) value = str(t & 0x1f);
  else {
    switch (t) {
      case 0xc0: value = null; break;
      case 0xc2: value = false; break;
      case 0xc3: value = true; break;
      case 0xc4: case 0xc5: case 0xc6: {
        const n = u(1 << (t - 0xc4));
        need(n);
        value = bytes.subarray(pos, pos + n);
        pos += n;
        break;
      }
      case 0xca: need(4); value = view.getFloat32(pos, false); pos += 4; break;
      case 0xcb: need(8); value = view.getFloat64(pos, false); pos += 8; break;
      case 0xcc: value = u(1); break;
      case 0xcd: value = u(2); break;
      case 0xce: value = u(4); break;
      case 0xcf: value = u(8); break;
      case 0xd0: value = s(1); break;
      case 0xd1: value = s(2); break;
      case 0xd2: value = s(4); break;
      case 0xd3: value = s(8); break;
      case 0xd9: value = str(u(1)); break;
      case 0xda: value = str(u(2)); break;
      case 0xdb: value = str(u(4)); break;
      case 0xdc: value = array(u(2)); break;
      case 0xdd: value = array(u(4)); break;
      case 0xde: value = map(u(2)); break;
      case 0xdf: value = map(u(4)); break;
      default:
        throw new ApcaFormatError(`${what}: unsupported msgpack type byte 0x${t.toString(16)}`, start);
    }
  }
  if (boxFloats && (t === 0xca || t === 0xcb)) value = new Number(value); // eslint-disable-line no-new-wrappers
  return [value, pos];
}

/** Reads exactly one msgpack value filling bytes[pos, end). */
export function readMsgpackWhole(bytes, pos, end, what, boxFloats = false) {
  const [value, next] = readMsgpack(bytes, pos, end, what, 0, boxFloats);
  if (next !== end) {
    throw new ApcaFormatError(`${what}: ${end - next} byte(s) after the msgpack value`, next);
  }
  return value;
}

/** The value with every boxed float (readMsgpack's `boxFloats`) turned back into a number. */
export function unbox(value) {
  if (value instanceof Number) return value.valueOf();
  if (Array.isArray(value)) return value.map(unbox);
  if (value instanceof Map) return new Map([...value].map(([k, v]) => [k, unbox(v)]));
  return value;
}
