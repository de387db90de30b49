// The headless-Chromium checks' shared part (check_viewer.mjs, check_gltf.mjs): their options
// and one page of the system's Chromium driven by playwright-core (no browser download).

import { mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';

import { chromium } from 'playwright-core';

/** `--name value` pairs over `defaults`; exit 2 with `usage` when a `required` one is missing. */
export function options(defaults, required, usage) {
  const opts = { chromium: '/usr/bin/chromium', ...defaults };
  const argv = process.argv.slice(2);
  for (let i = 0; i < argv.length; i += 2) opts[argv[i].replace(/^--/, '')] = argv[i + 1];
  if (required.some((name) => !opts[name])) {
    process.stderr.write(`usage: ${usage}\n`);
    process.exit(2);
  }
  return opts;
}

// The network is closed: without the background-networking switches Chromium waits on
// connections.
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

/**
 * Run `body(page, messages)` on a fresh page (messages: the page's console errors and
 * uncaught exceptions, as they come) in a throw-away profile; returns the exit code: 0, or 1
 * when `body` or the launch throws (reported on stderr as `name: …` with the messages).
 */
export async function withPage(name, { args = [], ...launch }, body) {
  const profile = mkdtempSync(join(tmpdir(), `apca-${name}-`));
  const messages = [];
  let context;
  try {
    context = await chromium.launchPersistentContext(profile, {
      executablePath: launch.chromium,
      headless: true,
      args: [...ARGS, ...args],
      timeout: 60000,
      ...(launch.viewport ? { viewport: launch.viewport } : {}),
    });
    const page = context.pages()[0] ?? (await context.newPage());
    page.on('console', (m) => m.type() === 'error' && messages.push(m.text()));
    page.on('pageerror', (e) => messages.push(String(e)));
    await body(page, messages);
    return 0;
  } catch (err) {
    process.stderr.write(`${name}: ${err.stack ?? err}\n${messages.join('\n')}\n`);
    return 1;
  } finally {
    if (context) await context.close();
    rmSync(profile, { recursive: true, force: true });
  }
}
