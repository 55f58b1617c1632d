// Golden vectors (proto/vectors): every .salam decodes to exactly the FAP
// integers of its .json and to its FCPs within the JSON's 1e-3 px rounding.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, readdirSync } from 'node:fs';
import { fileURLToPath } from 'node:url';
import { readContainer } from '../envelope.js';
import { assertFrames } from './golden.js';
import { decodePackets } from '../codec.js';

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
