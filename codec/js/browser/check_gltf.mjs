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

import { mkdtempSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

import { chromium } from 'playwright-core';

const opts = { chromium: '/usr/bin/chromium' };
const argv = process.argv.slice(2);
for (let i = 0; i < argv.length; i += 2) opts[argv[i].replace(/^--/, '')] = argv[i + 1];
if (!opts.url || !opts.out) {
  process.stderr.write('usage: check_gltf.mjs --url URL --out R.json [--chromium PATH]\n');
  process.exit(2);
}

// As check_viewer.mjs: the network is closed, so no background networking.
const ARGS = [
  '--headless',
  '--no-sandbox',
  '--disable-gpu',
  '--disable-quic',
  '--no-first-run',
  '--disable-background-networking',
  '--disable-component-update',
  '--disable-sync',
];

const profile = mkdtempSync(join(tmpdir(), 'apca-gltf-'));
const messages = [];
let context;
let code = 0;
try {
  context = await chromium.launchPersistentContext(profile, {
    executablePath: opts.chromium,
    headless: true,
    args: ARGS,
    timeout: 60000,
  });
  const page = context.pages()[0] ?? (await context.newPage());
  page.on('console', (m) => m.type() === 'error' && messages.push(m.text()));
  page.on('pageerror', (e) => messages.push(String(e)));
  await page.goto(opts.url, { waitUntil: 'load', timeout: 60000 });
  await page.waitForFunction(() => window.gltfCheck !== undefined, null, { timeout: 30000 });
  const result = await page.evaluate(() => window.gltfCheck.ready);
  if (result.error) throw new Error(`the page reports: ${result.error}`);
  writeFileSync(opts.out, JSON.stringify({ ...result, console: messages }));
} catch (err) {
  process.stderr.write(`${err.stack ?? err}\n${messages.join('\n')}\n`);
  code = 1;
} finally {
  if (context) await context.close();
  rmSync(profile, { recursive: true, force: true });
}
process.exit(code);
