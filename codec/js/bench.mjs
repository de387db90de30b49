#!/usr/bin/env node
// Decode throughput of the JavaScript decoder, from the bytes in memory to float32 [F, V, 3]:
//   node codec/js/bench.mjs [--repeat N] FILE.apca ...
// One JSON line per file: {file, F, V, bytes, full_s, model_s, frames_s} (best of N wall times;
// model_s = container + entropy decode + dequantisation, frames_s = the reconstruction).

import { readFileSync } from 'node:fs';
import { basename } from 'node:path';

import { decodeFrames, decodeModel } from './src/apca.mjs';

const args = process.argv.slice(2);
let repeat = 5;
const files = [];
for (let i = 0; i < args.length; i++) {
  if (args[i] === '--repeat') repeat = Number(args[++i]);
  else files.push(args[i]);
}
if (!files.length || !(repeat >= 1)) {
  process.stderr.write('usage: bench.mjs [--repeat N] FILE.apca ...\n');
  process.exit(2);
}

function best(fn) {
  let b = Infinity;
  let out;
  for (let r = 0; r < repeat; r++) {
    const t0 = process.hrtime.bigint();
    out = fn();
    b = Math.min(b, Number(process.hrtime.bigint() - t0) / 1e9);
  }
  return [b, out];
}

// Warm-up: every file decoded WARM times before any is timed, so that the optimising JIT has
// compiled the hot loops (one decode leaves the first file timed mostly in baseline code).
const WARM = 3;
const inputs = files.map((file) => new Uint8Array(readFileSync(file)));
for (let r = 0; r < WARM; r++) for (const bytes of inputs) decodeFrames(decodeModel(bytes));

for (const [f, file] of files.entries()) {
  const bytes = inputs[f];
  const [full] = best(() => decodeFrames(decodeModel(bytes)));
  const [model, m] = best(() => decodeModel(bytes));
  const [frames] = best(() => decodeFrames(m));
  const line = { file: basename(file), F: m.F, V: m.V, bytes: bytes.length, entropy: m.entropy, full_s: full, model_s: model, frames_s: frames };
  process.stdout.write(`${JSON.stringify(line)}\n`);
}
