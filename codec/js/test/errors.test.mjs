// Damaged files are refused with ApcaFormatError / ApcaVersionError, never decoded or crashed on.

import assert from 'node:assert/strict';
import test from 'node:test';

import { ApcaError, ApcaFormatError, ApcaVersionError, decode, readContainer } from '../src/apca.mjs';
import { msgpack, pack, unpack, vectorBytes, vectorIndex, withHead, withPayload } from './util.mjs';

const NAMES = Object.keys(vectorIndex());

function varint(p) {
  let v = 0;
  let n = 0;
  for (let scale = 1; ; scale *= 128) {
    const b = p[n++];
    v += (b & 0x7f) * scale;
    if (!(b & 0x80)) return [v, n];
  }
}

function leb128(v) {
  const out = [];
  do {
    out.push((v % 128) | (v >= 128 ? 0x80 : 0));
    v = Math.floor(v / 128);
  } while (v > 0);
  return out;
}

function refused(bytes, Class = ApcaFormatError, pattern = undefined) {
  let error = null;
  try {
    decode(bytes);
  } catch (e) {
    error = e;
  }
  assert.ok(error, 'decoded a damaged file');
  assert.ok(error instanceof Class, `${error?.name}: ${error?.message}`);
  if (pattern) assert.match(error.message, pattern);
  return error;
}

test('every truncation of every vector is refused', () => {
  for (const name of NAMES) {
    const bytes = vectorBytes(name);
    for (let n = 0; n < bytes.length; n++) refused(bytes.subarray(0, n));
  }
});

test('every flipped byte of every vector is refused', () => {
  for (const name of NAMES) {
    const bytes = vectorBytes(name);
    for (let i = 0; i < bytes.length; i++) {
      const bad = bytes.slice();
      bad[i] ^= 0xff;
      refused(bad, i === 4 ? ApcaVersionError : ApcaFormatError);
    }
  }
});

test('a byte after the last payload is refused', () => {
  const bytes = vectorBytes('rd_mesh');
  const longer = new Uint8Array(bytes.length + 1);
  longer.set(bytes);
  refused(longer, ApcaFormatError, /total_length/);
});

test('major version 2 is a version error; a later minor decodes', () => {
  const chunks = unpack(vectorBytes('rd_context'));
  refused(pack(chunks, { major: 2 }), ApcaVersionError);
  assert.equal(decode(pack(chunks, { minor: 3 })).version, '1.3');
});

test('unknown chunks: optional ones are skipped, required ones refused', () => {
  const chunks = unpack(vectorBytes('rd_mesh'));
  const extra = { type: 201, flags: 0, payload: Uint8Array.of(1, 2, 3) };
  const ok = decode(pack([...chunks, extra]));
  assert.deepEqual(ok.frames, decode(vectorBytes('rd_mesh')).frames);
  refused(pack([...chunks, { ...extra, flags: 1 }]), ApcaFormatError, /unknown chunk type 201/);
  refused(pack([...chunks, chunks[1]]), ApcaFormatError, /twice/);
  // A skipped chunk's CRC is checked too.
  const table = unpack(pack([...chunks, extra]));
  const bad = pack([...chunks, extra]);
  bad[bad.length - 1] ^= 1;
  assert.equal(table.length, chunks.length + 1);
  refused(bad, ApcaFormatError, /chunk 201: CRC-32/);
  refused(pack([chunks[1], chunks[0], ...chunks.slice(2)]), ApcaFormatError, /first chunk must be HEAD/);
  refused(pack(chunks.filter((c) => c.type !== 3)), ApcaFormatError, /BASES is missing/);
  refused(pack(chunks.map((c) => (c.type === 6 ? { ...c, flags: 0 } : c))), ApcaFormatError, /FACES: required flag/);
});

test('HEAD fields are validated before any stream', () => {
  const bytes = vectorBytes('rd_mesh');
  const cases = [
    [(h) => h.set('entropy', 4), /entropy/],
    [(h) => h.set('k', [8, 8, 31]), /k = /],
    [(h) => h.set('F', 0), /F = /],
    [(h) => h.set('fps', -1), /fps/],
    [(h) => h.set('affine', 1), /affine/],
    [(h) => h.set('predict_w', 5), /predict_w/],
    [(h) => h.set('encoder', 3), /encoder/],
    [(h) => h.get('steps').set('mean', 0), /steps.mean/],
    [(h) => h.delete('V'), /V = /],
    [(h) => h.set('T', 0), /predict = 1 requires T > 0/],
    [(h) => h.set('affine', true), /lin|AFFINE/],
    [(h) => h.get('steps').set('mean', 1), /steps.mean = 1, expected a msgpack float/],
    [(h) => h.get('steps').set('coeffs', [new Number(0.5), 2, new Number(0.5)]), /steps.coeffs\[1\] = 2, expected a msgpack float/],
    [(h) => h.get('steps').set('lin', new Number(Infinity)), /steps.lin/],
    [(h) => h.get('steps').set('lin', new Number(0.5)), /lin\/trans = 0.5\/0, expected 0 when affine is false/],
  ];
  for (const [edit, pattern] of cases) refused(withHead(bytes, edit), ApcaFormatError, pattern);
  const ctx = vectorBytes('rd_context');
  refused(withHead(ctx, (h) => { h.set('predict', 0); h.set('predict_w', 0); }), ApcaFormatError, /entropy 3 requires predict = 1/);
  // Unknown keys are ignored, and so is predict_w with predict 0.
  assert.deepEqual(decode(withHead(bytes, (h) => h.set('future', [1, 2]))).frames, decode(bytes).frames);
  const idx = vectorBytes('rd_index');
  assert.deepEqual(decode(withHead(idx, (h) => h.set('predict_w', 3))).frames, decode(idx).frames);
  // lin and trans of 0 may be msgpack integers (only a positive step must be a float).
  const zeroInts = (h) => { h.get('steps').set('lin', 0); h.get('steps').set('trans', 0); };
  assert.deepEqual(decode(withHead(idx, zeroInts)).frames, decode(idx).frames);
});

test('the decoded-size bound of §9.1 is checked before decoding, naming the chunk', () => {
  const bytes = vectorBytes('rd_index');
  const e = refused(withHead(bytes, (h) => h.set('F', 2 ** 24)), ApcaFormatError, /COEFFS: HEAD promises a decoded size of \d+ bytes, above the bound \d+/);
  assert.ok(e.offset > 0);
  refused(withHead(bytes, (h) => h.set('V', 2 ** 26)), ApcaFormatError, /MEAN: HEAD promises/);
});

test('codec 1: a zstd frame of the wrong declared size is refused before decompressing', () => {
  const tiny = vectorBytes('tiny');
  refused(withHead(tiny, (h) => h.set('V', 5)), ApcaFormatError, /MEAN: zstd frame declares 48 bytes, expected 4·15/);
  refused(withPayload(tiny, 2, (p) => Uint8Array.of(...p, 0)), ApcaFormatError, /MEAN: 1 byte\(s\) after the zstd frame/);
  // A skippable frame after the frame (zstd tools skip it; the format does not).
  const skippable = [0x50, 0x2a, 0x4d, 0x18, 1, 0, 0, 0, 7];
  const bad = withPayload(tiny, 3, (p) => Uint8Array.of(...p, ...skippable));
  const e = refused(bad, ApcaFormatError, /BASES: 9 byte\(s\) after/);
  const bases = readContainer(bad).chunks.find((c) => c.type === 3);
  assert.equal(e.offset, bases.start + bases.length - skippable.length);
  refused(withPayload(tiny, 2, (p) => p.subarray(0, p.length - 1)), ApcaFormatError, /MEAN: zstd/);
});

test('ANS streams: left-over words or header bytes, short streams and bad models are refused', () => {
  for (const name of ['rd_mesh', 'rd_index', 'rd_context']) {
    const bytes = vectorBytes(name);
    for (const type of [2, 3, 4]) {
      refused(withPayload(bytes, type, (p) => Uint8Array.of(...p, 1, 0, 0, 0)), ApcaFormatError);
      refused(withPayload(bytes, type, (p) => Uint8Array.of(...p, 1, 0)), ApcaFormatError, /whole 32-bit words/);
      refused(withPayload(bytes, type, (p) => p.subarray(0, p.length - 4)), ApcaFormatError);
      // One more header byte (H + 1, a zero inserted after the header area).
      refused(
        withPayload(bytes, type, (p) => {
          const [h, n] = varint(p);
          return Uint8Array.of(...leb128(h + 1), ...p.subarray(n, n + h), 0, ...p.subarray(n + h));
        }),
        ApcaFormatError,
      );
    }
  }
  // A model word with j ≥ 64 in codec 2: COEFFS's first column block of rd_index.
  const idx = vectorBytes('rd_index');
  refused(
    withPayload(idx, 4, (p) => {
      const q = p.slice();
      // After H: the first column block's varint L, then its 3-byte model word (j: top bits).
      const [, n] = varint(q);
      const [L, m] = varint(q.subarray(n));
      assert.ok(L > 0 && L <= 16384, `L = ${L}`);
      q[n + m + 2] = 0xff;
      return q;
    }),
    ApcaFormatError,
    /j = /,
  );
});

test('FACES indices outside [0, V) are refused', () => {
  const tiny = vectorBytes('tiny');
  refused(withHead(tiny, (h) => h.set('V', 3)), ApcaFormatError);
  const r = decode(vectorBytes('rd_mesh'));
  assert.equal(r.T, 50);
  for (const x of r.faces) assert.ok(x < r.V);
});

test('errors are ApcaError subclasses with a byte offset where one is known', () => {
  const bad = vectorBytes('tiny').slice();
  bad[0] = 0;
  const e = refused(bad);
  assert.ok(e instanceof ApcaError);
  assert.equal(e.offset, 0);
  assert.throws(() => decode([1, 2, 3]), TypeError);
  assert.deepEqual(Array.from(msgpack({ a: 1 })), [0xdf, 0, 0, 0, 1, 0xdb, 0, 0, 0, 1, 0x61, 1]);
});

test('FACES with T = 0: MAY be present with 0 codes, refused with any', () => {
  const idx = vectorBytes('rd_index');
  const tiny = unpack(vectorBytes('tiny'));
  const chunks = unpack(idx);
  // A zstd frame of empty content: magic, single-segment header with FCS 0, one empty raw block.
  const empty = Uint8Array.of(0x28, 0xb5, 0x2f, 0xfd, 0x20, 0x00, 0x01, 0x00, 0x00);
  const ok = decode(pack([...chunks, { type: 6, flags: 0, payload: empty }], { minor: 1 }));
  assert.deepEqual(ok.frames, decode(idx).frames);
  assert.equal(ok.faces, null);
  const faces = tiny.find((c) => c.type === 6);
  refused(pack([...chunks, faces], { minor: 1 }), ApcaFormatError, /FACES: zstd frame declares 48 bytes, expected 4·0 = 0/);
});

test('frames that overflow float32 are refused', () => {
  const bytes = vectorBytes('rd_index');
  refused(withHead(bytes, (h) => h.get('steps').set('mean', new Number(1e36))), ApcaFormatError, /overflows float32/);
});

test('FACES codecs 2 and 3 (§6.6): version, order byte, cap, leftover symbols', () => {
  const mixed = vectorBytes('faces_mixed');
  const reorder = vectorBytes('faces_reorder');
  refused(pack(unpack(mixed), { minor: 2 }), ApcaFormatError, /faces = 2 requires minor ≥ 3/);
  refused(withHead(mixed, (h) => h.set('faces', 4)), ApcaFormatError, /faces = 4/);
  refused(withPayload(mixed, 6, (p) => Uint8Array.of(2, ...p.subarray(1))), ApcaFormatError, /order byte 2/);
  refused(withPayload(reorder, 6, (p) => Uint8Array.of(1, ...p.subarray(1))), ApcaFormatError, /order byte 1, expected 0/);
  refused(withPayload(mixed, 6, (p) => Uint8Array.of(p[0], 6, ...p.subarray(2))), ApcaFormatError, /cap byte 6/);
  refused(withPayload(mixed, 6, (p) => Uint8Array.of(...p, 1, 0, 0, 0)), ApcaFormatError);
  // A huge stream count (FACE[0] = 2^32 − 1 symbols) is refused before anything is allocated.
  const huge = (p) => {
    const [, m] = varint(p.subarray(2)); // n_0, after the order and cap bytes
    return Uint8Array.of(p[0], p[1], ...leb128(2 ** 32 - 1), ...p.subarray(2 + m));
  };
  refused(withPayload(mixed, 6, huge), ApcaFormatError, /stream counts add up to/);
  // Read as codec 1 chain differences, the traversal payload is no zstd frame.
  refused(withHead(mixed, (h) => h.set('faces', 1)), ApcaFormatError, /FACES: expected a zstd frame/);
});

test('HEAD skin.keys (1.6, §5.4): spacing, tree, order and minor version are checked', () => {
  const bytes = vectorBytes('skin_keys');
  const cases = [
    [(h) => h.get('skin').set('keys', 0), /keys = 0, expected an integer in \[1, 11\]/],
    [(h) => h.get('skin').set('keys', 12), /keys = 12, expected an integer in \[1, 11\]/],
    [(h) => h.get('skin').delete('tree'), /skin.keys requires skin.tree/],
    [(h) => h.get('skin').set('order', 4), /order = 4, expected an integer in \[1, 3\]/],
  ];
  for (const [edit, pattern] of cases) refused(withHead(bytes, edit), ApcaFormatError, pattern);
  // order 3 without keys (a 1.5 hierarchy) is refused; keys in a 1.5 file too.
  const hinges = vectorBytes('skin_hinges');
  refused(withHead(hinges, (h) => h.get('skin').set('order', 3)), ApcaFormatError, /order = 3, expected an integer in \[1, 2\]/);
  refused(pack(unpack(bytes), { minor: 5 }), ApcaFormatError, /skin.keys requires minor ≥ 6/);
});
