// Golden vectors (proto/vectors): every .salam decodes to exactly the FAP
// integers of its .json and to its FCPs within the JSON's 1e-3 px rounding.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, readdirSync } from 'node:fs';
import { fileURLToPath } from 'node:url';
import { readContainer } from '../envelope.js';
import { assertFrames } from './golden.js';
import { decodePackets } from '../codec.js';
import { patchPixels } from '../bank.js';

const dir = fileURLToPath(new URL('../../proto/vectors/', import.meta.url));
const names = readdirSync(dir).filter((f) => f.endsWith('.salam')).map((f) => f.slice(0, -6));

test('there are golden vectors', () => assert.ok(names.length >= 3, names.join(',')));

for (const name of names) {
  test(`golden vector ${name}`, () => {
    const want = JSON.parse(readFileSync(`${dir}${name}.json`, 'utf8')).frames;
    const { frames } = decodePackets(readContainer(new Uint8Array(readFileSync(`${dir}${name}.salam`))));
    assertFrames(frames, want);
  });
}

// Every patch packet: its fields and its decoded samples exactly as Rust has them.
for (const name of names) {
  test(`golden vector ${name}: patches`, () => {
    const want = JSON.parse(readFileSync(`${dir}${name}.json`, 'utf8')).packets.filter((p) => p.type === 'patch');
    const got = readContainer(new Uint8Array(readFileSync(`${dir}${name}.salam`))).filter((p) => p.type === 'patch');
    assert.equal(got.length, want.length);
    got.forEach((p, i) => {
      const w = want[i];
      for (const k of ['slot', 'region', 'frame', 'pitch', 'step']) assert.equal(p[k], w[k], `${name} patch ${i} ${k}`);
      assert.deepEqual([p.key, p.origin, p.size, p.data.length], [w.key, w.origin, w.size, w.data_len]);
      assert.deepEqual(Array.from(patchPixels(p)), w.pixels, `${name} patch ${i} samples`);
    });
  });
}

test('patches_short has patches', () => {
  const want = JSON.parse(readFileSync(`${dir}patches_short.json`, 'utf8')).packets;
  assert.equal(want.filter((p) => p.type === 'patch').length, 3);
});
