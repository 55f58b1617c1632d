// Bad input: every corruption of a golden stream ends in a DecodeError or
// CodecError (the page reports it and waits for the next I-frame), never
// another exception, and never a hang.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { fileURLToPath } from 'node:url';
import { readContainer, parsePacket, parseRelayMessage } from '../envelope.js';
import { decodePackets, CodecError } from '../codec.js';
import { DecodeError } from '../postcard.js';

const path = (n) => fileURLToPath(new URL(`../../proto/vectors/${n}`, import.meta.url));
const bytes = (n) => new Uint8Array(readFileSync(path(n)));

function seeded(seed) {
  let s = seed >>> 0;
  return () => {
    s = (Math.imul(s, 1664525) + 1013904223) >>> 0;
    return s;
  };
}

test('container errors name the byte offset', () => {
  const good = bytes('short_lost_keyframe.salam');
  assert.throws(() => readContainer(good.subarray(0, 3)), (e) => e instanceof DecodeError && e.offset === 3);
  const bad = good.slice();
  bad[1] = 0;
  assert.throws(() => readContainer(bad), (e) => e instanceof DecodeError && e.offset === 1);
  const ver = good.slice();
  ver[5] = 9;
  assert.throws(() => readContainer(ver), (e) => e.offset === 5);
  assert.throws(() => readContainer(good.subarray(0, good.length - 1)), /truncated packet/);
});

// What each format-2 vector covers (keyframe pieces, face lost, lost
// packets and resync) is asserted in envelope2.test.js.

test('random corruption never throws anything but a decode error', () => {
  const rnd = seeded(7);
  for (const name of ['sample_default.salam', 'sample_q16_k5_intra.salam', 'short_lost_keyframe.salam']) {
    const good = bytes(name);
    for (let t = 0; t < 300; t++) {
      const b = good.slice(0, 6 + (rnd() % (good.length - 5)));
      for (let k = 0; k < 1 + (rnd() % 4); k++) b[6 + (rnd() % (b.length - 6 || 1))] ^= 1 << (rnd() % 8);
      try {
        decodePackets(readContainer(b));
      } catch (e) {
        assert.ok(e instanceof DecodeError || e instanceof CodecError, `${name} try ${t}: ${e.stack}`);
      }
    }
  }
});

test('relay messages carry a big-endian stream id', () => {
  const m = new Uint8Array([0, 0, 1, 2, 2]);
  const { id, packet } = parseRelayMessage(m);
  assert.equal(id, 258);
  assert.equal(packet.type, 'end');
  assert.throws(() => parseRelayMessage(new Uint8Array([1, 2])), DecodeError);
  assert.throws(() => parsePacket(new Uint8Array([7])), DecodeError);
});
