// Envelope format 2 (the golden vectors in proto/vectors):
// every packet's envelope fields as listed in the JSON, and one decoded frame
// per frame number (held frames included): FAPs exact, FCPs within 1e-3 px.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, readdirSync } from 'node:fs';
import { fileURLToPath } from 'node:url';
import { readContainer, parsePacket, parseKeyframeImage, KeyframeAssembler } from '../envelope.js';
import { assertFrames } from './golden.js';
import { decodePackets, Decoder, CodecError } from '../codec.js';
import { DecodeError } from '../postcard.js';

const dir = fileURLToPath(new URL('../../proto/vectors/', import.meta.url));
const names = readdirSync(dir).filter((f) => f.endsWith('.salam')).map((f) => f.slice(0, -6));
const load = (name) => readContainer(new Uint8Array(readFileSync(`${dir}${name}.salam`)));

function fields(p) {
  switch (p.type) {
    case 'header': return { type: 'header', codec_len: p.codec.length, epoch_us: p.epochUs, fps: p.fps, height: p.height, width: p.width };
    case 'frame': return { type: 'frame', count: p.count, face_lost: p.flags === 1, intra: p.intra, payload_len: p.payload.length, seq: p.seq, start: p.start };
    case 'keyframe': return { type: 'keyframe', len: p.data.length, offset: p.offset, total: p.total };
    case 'keepalive': return { type: 'keepalive', next: p.next, seq: p.seq };
    default: return { type: 'end', frames: p.frames, seq: p.seq };
  }
}

test('there are format-2 vectors', () => assert.ok(names.length >= 4, names.join(',')));

for (const name of names) {
  test(`format-2 vector ${name}`, () => {
    const want = JSON.parse(readFileSync(`${dir}${name}.json`, 'utf8'));
    const packets = load(name);
    assert.deepEqual(packets.map(fields), want.packets, 'envelope fields');
    const { frames } = decodePackets(packets);
    assertFrames(frames, want.frames);
  });
}

test('format 2: the keyframe pieces make the image: its rectangle, then the JPEG', () => {
  const a = new KeyframeAssembler();
  let blob = null;
  for (const p of load('short_lost_keyframe')) if (p.type === 'keyframe') blob = a.add(p) ?? blob;
  const { rect, jpeg } = parseKeyframeImage(blob);
  assert.deepEqual(rect, [180, 90, 300, 360]);
  // The vector's "JPEG" is bytes i % 251 (decoders only pass them on).
  assert.ok(jpeg.length === 1500 && jpeg.every((b, i) => b === i % 251), 'the whole image, in order');
  assert.throws(() => parseKeyframeImage(new Uint8Array([1, 2, 0, 4])), /empty/);
});

test('format 2: a lost packet is noticed and the next I packet resyncs', () => {
  const packets = load('sample_q16_k5_intra');
  const dec = new Decoder(packets[0]);
  const frames = packets.filter((p) => p.type === 'frame');
  dec.decode(frames[0]);
  assert.throws(() => dec.decode(frames[2]), (e) => e instanceof CodecError && e.kind === 'gap');
  assert.throws(() => dec.decode(frames[3]), (e) => e.kind === 'nointra');
  const k = frames.findIndex((p, i) => i > 3 && p.intra);
  assert.equal(dec.decode(frames[k]).at(-1).index, frames[k].start.index + frames[k].count - 1);
  assert.throws(() => decodePackets(packets.filter((p) => p !== frames[2])), (e) => e.kind === 'gap');
});

test('format 2: malformed packets are decode errors', () => {
  assert.throws(() => parsePacket(new Uint8Array([0x10, 1, 0])), /format 1, this reader needs format 2/);
  assert.throws(() => parsePacket(new Uint8Array([0xc0, 0x03, 0])), DecodeError); // I packet with a skip
  assert.throws(() => parsePacket(new Uint8Array([0x41, 5, 9])), /trailing/);
  assert.throws(() => parsePacket(new Uint8Array([0x11, 4, 3, 1, 2])), /past the end/);
  assert.throws(() => parsePacket(new Uint8Array([0x20])), /unknown packet type 0x20/);
  const p = parsePacket(new Uint8Array([0x83, 0x2f, 0x05, 0xaa]));
  assert.deepEqual([p.seq, p.count, p.start.skip, p.payload.length], [3, 3, 20, 1]);
});
