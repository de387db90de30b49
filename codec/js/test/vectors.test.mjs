// Every conformance vector of spec/vectors/ decodes to its expected frames (within 1e-6 of the
// bounding-box diagonal, §10) and its dequantised model equals the reference's exactly.

import assert from 'node:assert/strict';
import { createHash } from 'node:crypto';
import test from 'node:test';

import { decode, decodeFrames, decodeModel, readContainer } from '../src/apca.mjs';
import { readMsgpackWhole } from '../src/bytes.mjs';
import { errorOverDiagonal, vectorBytes, vectorIndex, vectorNpz } from './util.mjs';

const INDEX = vectorIndex();

/** §5's formula, one frame, vertex and axis at a time, in binary64 (the kernel's reference);
 * with a skin, §5.2's S_t(v) = Σ_k w (R y + τ) from the quaternions, before A_t. */
function naiveFrames(m) {
  const { F, V, k, mean, bases, coeffs, affineTrack: A, skin } = m;
  const out = new Float32Array(F * V * 3);
  for (let t = 0; t < F; t++) {
    for (let v = 0; v < V; v++) {
      let y = [0, 1, 2].map((a) => {
        let s = mean[3 * v + a];
        for (let i = 0; i < k[a]; i++) s += coeffs[a][t * k[a] + i] * bases[a][i * V + v];
        return s;
      });
      if (skin) {
        const s = [0, 0, 0];
        for (let j = 0; j < skin.K; j++) {
          const i = t * skin.B + skin.indices[v * skin.K + j];
          const [qw, qx, qy, qz] = skin.rotations.subarray(4 * i, 4 * i + 4);
          const n = qw * qw + qx * qx + qy * qy + qz * qz;
          const f = n > 0 ? 2 / n : 0;
          const r = [
            [1 - f * (qy * qy + qz * qz), f * (qx * qy - qw * qz), f * (qx * qz + qw * qy)],
            [f * (qx * qy + qw * qz), 1 - f * (qx * qx + qz * qz), f * (qy * qz - qw * qx)],
            [f * (qx * qz - qw * qy), f * (qy * qz + qw * qx), 1 - f * (qx * qx + qy * qy)],
          ];
          const w = skin.weights[v * skin.K + j];
          for (let a = 0; a < 3; a++) s[a] += w * (r[a][0] * y[0] + r[a][1] * y[1] + r[a][2] * y[2] + skin.translations[3 * i + a]);
        }
        y = s;
      }
      for (let r = 0; r < 3; r++) {
        out[(t * V + v) * 3 + r] = A
          ? A[12 * t + 3 * r] * y[0] + A[12 * t + 3 * r + 1] * y[1] + A[12 * t + 3 * r + 2] * y[2] + A[12 * t + 9 + r]
          : y[r];
      }
    }
  }
  return out;
}

/** The model restricted to its first V − 1 vertices (an odd count where V is even). */
function dropLastVertex(m) {
  const V = m.V - 1;
  const bases = m.bases.map((B, a) => {
    const out = new Float64Array(m.k[a] * V);
    for (let i = 0; i < m.k[a]; i++) out.set(B.subarray(i * m.V, i * m.V + V), i * V);
    return out;
  });
  const skin = m.skin && { ...m.skin, indices: m.skin.indices.slice(0, m.skin.K * V), weights: m.skin.weights.slice(0, m.skin.K * V) };
  return { ...m, V, mean: m.mean.slice(0, 3 * V), bases, skin, _basesT: undefined, _wasm: undefined };
}

test('the index lists the vectors of every codec', () => {
  const names = Object.keys(INDEX);
  assert.ok(names.length >= 7, `only ${names.length} vectors`);
  const codecs = new Set(names.map((n) => decodeModel(vectorBytes(n)).entropy));
  assert.deepEqual([...codecs].sort(), [1, 2, 3]);
});

for (const [name, entry] of Object.entries(INDEX)) {
  test(`vector ${name}`, async () => {
    const bytes = vectorBytes(name);
    assert.equal(bytes.length, entry.bytes);
    assert.equal(createHash('sha256').update(bytes).digest('hex'), entry.sha256);
    const hex = Array.from(bytes.subarray(0, 20), (b) => b.toString(16).padStart(2, '0')).join(' ');
    assert.equal(hex, entry.preamble_hex);

    const npz = await vectorNpz(name);
    const r = decode(bytes);
    assert.equal(r.version, entry.version);
    const [F, V] = npz.frames.shape;
    assert.equal(r.F, F);
    assert.equal(r.V, V);
    assert.equal(r.frames.length, F * V * 3);
    const err = errorOverDiagonal(r.frames, npz.frames.data);
    assert.ok(err <= 1e-6, `${name}: max error ${err} of the diagonal`);

    // The decoded triangle list, where the vector records it (FACES codecs 2 and 3, §6.6).
    if (npz.faces) assert.deepEqual(Array.from(r.faces), Array.from(npz.faces.data), 'faces');
    // The dequantised model (§5) is q·Δ in binary64: equal bit for bit.
    const m = r.model;
    assert.deepEqual(Array.from(m.mean), Array.from(npz.mean.data), 'mean');
    for (const [a, axis] of ['x', 'y', 'z'].entries()) {
      assert.deepEqual(npz[`bases_${axis}`].shape, [m.k[a], V]);
      assert.deepEqual(Array.from(m.bases[a]), Array.from(npz[`bases_${axis}`].data), `bases_${axis}`);
      assert.deepEqual(Array.from(m.coeffs[a]), Array.from(npz[`coeffs_${axis}`].data), `coeffs_${axis}`);
    }
    if (npz.skin_weights) {
      // The dequantised skin (§5.2), binary64, bit for bit; every vertex's weights sum to 1.
      assert.deepEqual(Array.from(m.skin.indices), Array.from(npz.skin_indices.data), 'skin indices');
      for (const f of ['weights', 'rotations', 'translations']) {
        assert.deepEqual(Array.from(m.skin[f]), Array.from(npz[`skin_${f}`].data), `skin ${f}`);
      }
      if (npz.skin_parents) {
        // 1.5: the hierarchy, and its world tracks composed bit for bit (§5.3).
        assert.deepEqual(Array.from(m.skin.parents), Array.from(npz.skin_parents.data), 'skin parents');
        assert.deepEqual(Array.from(m.skin.pivots), Array.from(npz.skin_pivots.data), 'skin pivots');
      }
      for (let v = 0; v < V; v++) {
        let sum = 0;
        for (let j = 0; j < m.skin.K; j++) sum += m.skin.weights[v * m.skin.K + j];
        assert.equal(sum, 1, `vertex ${v}'s weights`);
      }
    } else {
      assert.equal(m.skin, null);
    }
    const A = npz.affine.data; // [F, 4, 4]
    for (let t = 0; t < F; t++) {
      for (let i = 0; i < 3; i++) {
        for (let j = 0; j < 4; j++) {
          const want = A[16 * t + 4 * i + j];
          const got = m.affineTrack ? m.affineTrack[j < 3 ? 12 * t + 3 * i + j : 12 * t + 9 + i] : +(i === j);
          assert.equal(got, want, `affine[${t}][${i}][${j}]`);
        }
      }
    }

    // Both blocked kernels (WebAssembly SIMD, JavaScript) are §5's formula, bit for bit, for
    // even and odd vertex counts.
    const naive = naiveFrames(m);
    assert.deepEqual(r.frames, naive);
    for (const kernel of ['wasm', 'js']) {
      assert.deepEqual(decodeFrames(m, 0, F, { kernel }), naive, kernel);
      if (V > 1) {
        const odd = dropLastVertex(m);
        assert.deepEqual(decodeFrames(odd, 0, F, { kernel }), naiveFrames(odd), `${kernel}, V − 1`);
      }
    }
    // A frame range (blocks of 4 frames from an odd start) is the same frames.
    for (const [a, b] of [[1, F], [F - 1, F], [0, Math.min(F, 5)], [2, 2]]) {
      for (const kernel of ['wasm', 'js']) {
        assert.deepEqual(decodeFrames(m, a, b, { kernel }), r.frames.slice(a * V * 3, b * V * 3), `frames [${a}, ${b}), ${kernel}`);
      }
    }
  });
}

test('worked example of §11: tiny.apca', () => {
  const bytes = vectorBytes('tiny');
  const { chunks } = readContainer(bytes);
  assert.deepEqual(
    chunks.map((c) => [c.type, c.flags, c.length]),
    [[1, 1, 226], [2, 1, 46], [3, 1, 35], [4, 1, 35], [5, 1, 82], [6, 0, 29]],
  );
  assert.deepEqual(chunks.map((c) => c.start), [76, 302, 348, 383, 418, 500]);
  const head = readMsgpackWhole(bytes, 76, 302, 'HEAD');
  assert.equal(head.get('F'), 3);
  assert.deepEqual(head.get('steps').get('coeffs'), [2 ** -27, 2 ** -27, 2 ** -26]);
  const r = decode(bytes);
  assert.deepEqual(Array.from(r.faces), [0, 1, 2, 0, 1, 3, 0, 2, 3, 1, 2, 3]);
  assert.equal(r.fps, 30);
});
