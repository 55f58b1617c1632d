// Golden vectors (proto/vectors): every .salam decodes to exactly the FAP
// integers of its .json and to its FCPs within the JSON's 1e-3 px rounding.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, readdirSync } from 'node:fs';
import { fileURLToPath } from 'node:url';
import { readContainer } from '../envelope.js';
import { decodePackets } from '../codec.js';

const dir = fileURLToPath(new URL('../../proto/vectors/', import.meta.url));
const names = readdirSync(dir).filter((f) => f.endsWith('.salam')).map((f) => f.slice(0, -6));

test('there are golden vectors', () => assert.ok(names.length >= 3, names.join(',')));

for (const name of names) {
  test(`golden vector ${name}`, () => {
    const want = JSON.parse(readFileSync(`${dir}${name}.json`, 'utf8')).frames;
    const { frames } = decodePackets(readContainer(new Uint8Array(readFileSync(`${dir}${name}.salam`))));
    assert.equal(frames.length, want.length, 'frame count');
    frames.forEach((f, i) => {
      const w = want[i];
      assert.equal(f.index, w.index);
      assert.equal(f.faceLost, w.face_lost, `frame ${i} face_lost`);
      const faps = {};
      for (let k = 1; k < 79; k++) if (f.faps[k] !== 0) faps[String(k)] = f.faps[k];
      assert.deepEqual(faps, w.faps, `frame ${i} FAPs`);
      f.fcps.forEach((p, j) => {
        for (let c = 0; c < 2; c++) {
          // The JSON rounds to 1e-3: the decoded f32 is within half of that plus float noise.
          const e = Math.abs(p[c] - w.fcps[j][c]);
          assert.ok(e <= 1e-3, `frame ${i} FCP ${j + 1}: ${p[c]} vs ${w.fcps[j][c]}`);
        }
      });
    });
  });
}
