#!/usr/bin/env node
// Command line of the JavaScript decoder:
//   node codec/js/cli.mjs info FILE.apca            one JSON line: F, V, T, k, fps, codec, skin, bpvf
//   node codec/js/cli.mjs decode FILE.apca OUT.f32  frames as raw little-endian float32 [F, V, 3]
// Exit codes: 0 done, 1 a bad file, 2 a usage error.

import { readFileSync, renameSync, writeFileSync } from 'node:fs';

import { ApcaError, decode } from './src/apca.mjs';

const [cmd, input, output] = process.argv.slice(2);
if (!['info', 'decode'].includes(cmd) || !input || (cmd === 'decode' && !output)) {
  process.stderr.write('usage: cli.mjs info FILE.apca | cli.mjs decode FILE.apca OUT.f32\n');
  process.exit(2);
}
try {
  const r = decode(new Uint8Array(readFileSync(input)));
  if (cmd === 'info') {
    const m = r.model;
    const info = { version: r.version, F: r.F, V: r.V, T: r.T, k: m.k, fps: r.fps, affine: m.affine, entropy: m.entropy, predict: m.predict, skin: m.skin ? { B: m.skin.B, K: m.skin.K } : null, bpvf: r.bpvf };
    process.stdout.write(`${JSON.stringify(info)}\n`);
  } else {
    const tmp = `${output}.tmp-${process.pid}`;
    writeFileSync(tmp, new Uint8Array(r.frames.buffer, r.frames.byteOffset, r.frames.byteLength));
    renameSync(tmp, output);
  }
} catch (e) {
  if (!(e instanceof ApcaError)) throw e;
  process.stderr.write(`cli.mjs: ${input}: ${e.message}\n`);
  process.exit(1);
}
