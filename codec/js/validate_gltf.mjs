#!/usr/bin/env node
// The Khronos glTF validator (npm gltf-validator) on one .glb or .gltf file:
//
//   node codec/js/validate_gltf.mjs FILE [--out report.json]
//
// Prints the issue counts as JSON ({errors, warnings, infos, hints, messages: the first 50});
// --out writes the validator's whole report. Exit 1 when it finds an error.

import { readFileSync, writeFileSync } from 'node:fs';

import validator from 'gltf-validator';

const argv = process.argv.slice(2);
if (argv.length !== 1 && argv.length !== 3) {
  process.stderr.write('usage: validate_gltf.mjs FILE [--out report.json]\n');
  process.exit(2);
}
const report = await validator.validateBytes(new Uint8Array(readFileSync(argv[0])), {
  maxIssues: 0,
  writeTimestamp: false,
});
if (argv[1] === '--out') writeFileSync(argv[2], JSON.stringify(report, null, 1));
const issues = report.issues;
const summary = {
  errors: issues.numErrors,
  warnings: issues.numWarnings,
  infos: issues.numInfos,
  hints: issues.numHints,
  messages: issues.messages.slice(0, 50).map((m) => `${m.severity} ${m.code} ${m.pointer ?? ''}: ${m.message}`),
};
process.stdout.write(`${JSON.stringify(summary)}\n`);
process.exit(issues.numErrors ? 1 : 0);
