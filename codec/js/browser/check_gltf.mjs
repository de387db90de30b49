#!/usr/bin/env node
// Drives gltf.html in a real headless Chromium (playwright-core, the system's browser; no
// browser download): three.js loads a glTF asset, plays its animation to each frame and reads
// every vertex back through its CPU skinning and morph evaluation.
//
//   node codec/js/browser/check_gltf.mjs --url http://127.0.0.1:PORT/codec/js/browser/gltf.html?file=...&frames=0,4
//       --out result.json [--chromium /usr/bin/chromium]
//
// result.json: {type, bones, morphTargets, keys, tracks, positions: {t: [V·3 numbers]},
// console (page errors)}. Exit 1 when the page reports an error.

import { writeFileSync } from 'node:fs';

import { options, withPage } from './chromium.mjs';

const opts = options({}, ['url', 'out'], 'check_gltf.mjs --url URL --out R.json [--chromium PATH]');

const code = await withPage('check_gltf', { chromium: opts.chromium }, async (page, messages) => {
  await page.goto(opts.url, { waitUntil: 'load', timeout: 60000 });
  await page.waitForFunction(() => window.gltfCheck !== undefined, null, { timeout: 30000 });
  const result = await page.evaluate(() => window.gltfCheck.ready);
  if (result.error) throw new Error(`the page reports: ${result.error}`);
  writeFileSync(opts.out, JSON.stringify({ ...result, console: messages }));
});
process.exit(code);
