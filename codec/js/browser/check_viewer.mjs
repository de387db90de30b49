#!/usr/bin/env node
// Drives viewer.html in a real headless Chromium (playwright-core, the system's browser; no
// browser download) and reports what the page shows:
//
//   node codec/js/browser/check_viewer.mjs --url http://127.0.0.1:PORT/codec/js/viewer.html?file=...
//       --frame T --out result.json --screenshot shot.png [--chromium /usr/bin/chromium]
//
// result.json: {info, positions (frame T, V·3 numbers as the mesh's buffer holds them), pixels
// (canvas pixels that differ from the background, in all and per half: decoded | reference), played (frames advanced while playing),
// webgl (the renderer string), console (page errors)}. Exit 1 when the page reports an error.

import { writeFileSync } from 'node:fs';

import { options, withPage } from './chromium.mjs';

const opts = options(
  { frame: '0' },
  ['url', 'out', 'screenshot'],
  'check_viewer.mjs --url URL --frame T --out R.json --screenshot S.png',
);

// SwiftShader gives WebGL without a GPU.
const launch = {
  chromium: opts.chromium,
  args: ['--use-angle=swiftshader', '--enable-unsafe-swiftshader'],
  viewport: { width: 900, height: 600 },
};
const code = await withPage('check_viewer', launch, async (page, messages) => {
  await page.goto(opts.url, { waitUntil: 'load', timeout: 60000 });
  await page.waitForFunction(() => window.apcaViewer !== undefined, null, { timeout: 30000 });
  await page.evaluate(() => window.apcaViewer.ready);
  const error = await page.evaluate(() => window.apcaViewer.error());
  if (error) throw new Error(`the page reports: ${error}`);
  const t = Number(opts.frame);
  const positions = await page.evaluate((f) => window.apcaViewer.positions(f), t);
  const info = await page.evaluate(() => window.apcaViewer.info());
  const webgl = await page.evaluate(() => {
    const gl = document.querySelector('#view canvas').getContext('webgl2');
    const ext = gl && gl.getExtension('WEBGL_debug_renderer_info');
    return gl ? (ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER)) : null;
  });
  // Pixels of the WebGL canvas that are not the clear colour (0x20242b): the mesh is drawn.
  const pixels = await page.evaluate(() => {
    const src = document.querySelector('#view canvas');
    const c = document.createElement('canvas');
    c.width = src.width;
    c.height = src.height;
    const g = c.getContext('2d');
    g.drawImage(src, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    let left = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (Math.abs(d[i] - 0x20) + Math.abs(d[i + 1] - 0x24) + Math.abs(d[i + 2] - 0x2b) > 24) {
        n++;
        if ((i / 4) % c.width < c.width / 2) left++;
      }
    }
    return { drawn: n, left, right: n - left, total: c.width * c.height };
  });
  await page.screenshot({ path: opts.screenshot });
  // Play for a moment: the frame moves on.
  const played = await page.evaluate(async () => {
    const v = window.apcaViewer;
    const before = v.info().frame;
    v.play(true);
    await new Promise((r) => setTimeout(r, 400));
    v.play(false);
    return (v.info().frame - before + v.info().F) % v.info().F;
  });
  await page.evaluate((f) => window.apcaViewer.setFrame(f), t);
  const result = { info, positions, pixels, played, webgl, console: messages };
  writeFileSync(opts.out, JSON.stringify(result));
  process.stdout.write(
    `frame ${t}: ${positions.length / 3} vertices; ${pixels.drawn} of ${pixels.total} pixels drawn; ` +
      `renderer ${webgl}; screenshot ${opts.screenshot}\n`,
  );
});
process.exit(code);
