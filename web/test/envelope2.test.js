// Envelope format 2 (the golden vectors in proto/vectors):
// every packet's envelope fields as listed in the JSON, and one decoded frame
// per frame number (held frames included): FAPs exact, FCPs within 1e-3 px.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync, readdirSync } from 'node:fs';
import { fileURLToPath } from 'node:url';
import { readContainer, parsePacket, parseMessage, parseRelayMessage, parseKeyframeImage, KeyframeAssembler, audioTimeUs } from '../envelope.js';
import { assertFrames } from './golden.js';
import { decodePackets, Decoder, CodecError } from '../codec.js';
import { DecodeError } from '../postcard.js';
import { patchPixels } from '../bank.js';

const dir = fileURLToPath(new URL('../../proto/vectors/', import.meta.url));
const names = readdirSync(dir).filter((f) => f.endsWith('.salam')).map((f) => f.slice(0, -6));
const load = (name) => readContainer(new Uint8Array(readFileSync(`${dir}${name}.salam`)));

function fields(p) {
  switch (p.type) {
    case 'header': {
      const h = { type: 'header', codec_len: p.codec.length, epoch_us: p.epochUs, fps: p.fps, height: p.height, width: p.width };
      if (p.audio) h.audio = { channels: p.audio.channels, codec: p.audio.codec, frame_us: p.audio.frameUs, sample_rate: p.audio.sampleRate };
      return h;
    }
    case 'audio': return { type: 'audio', index: p.index, len: p.data.length, sum: p.data.reduce((a, b) => a + b, 0) };
    case 'frame': return { type: 'frame', count: p.count, face_lost: p.flags === 1, intra: p.intra, payload_len: p.payload.length, seq: p.seq, start: p.start };
    case 'keyframe': return { type: 'keyframe', len: p.data.length, offset: p.offset, total: p.total };
    case 'keepalive': return { type: 'keepalive', next: p.next, seq: p.seq };
    case 'patch': return { type: 'patch', data_len: p.data.length, frame: p.frame, key: p.key, origin: p.origin, pitch: p.pitch, pixels: Array.from(patchPixels(p)), region: p.region, size: p.size, slot: p.slot, step: p.step };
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
  assert.throws(() => parsePacket(new Uint8Array([0x10, 1, 0])), /format 1, this reader needs format 2 or 3/);
  assert.throws(() => parsePacket(new Uint8Array([0xc0, 0x03, 0])), DecodeError); // I packet with a skip
  assert.throws(() => parsePacket(new Uint8Array([0x41, 5, 9])), /trailing/);
  assert.throws(() => parsePacket(new Uint8Array([0x11, 4, 3, 1, 2])), /past the end/);
  assert.throws(() => parsePacket(new Uint8Array([0x13])), /unknown packet type 0x13/);
  assert.throws(() => parsePacket(new Uint8Array([0x12])), DecodeError); // a patch cut short
  assert.throws(() => parsePacket(new Uint8Array([0x12, 16, 0, 0, 0])), /slot 16/);
  const p = parsePacket(new Uint8Array([0x83, 0x2f, 0x05, 0xaa]));
  assert.deepEqual([p.seq, p.count, p.start.skip, p.payload.length], [3, 3, 20, 1]);
});

test('format 3: the voice vector has its audio packets on the face clock, and old files still read', () => {
  const packets = load('voice_short');
  const h = packets[0];
  assert.equal(h.version, 3);
  assert.deepEqual(h.audio, { codec: 1, sampleRate: 16000, channels: 1, frameUs: 60000, frameSamples: 960 });
  const audio = packets.filter((p) => p.type === 'audio').map((p) => p.index);
  assert.deepEqual(audio, [0, 1, 2, 3, 4, 5, 6, 7, 11, 12, 14, 15, 16, 17, 18, 19]);
  // Audio frame 2 (120 ms) starts with face frame 3 at 25 fps.
  assert.equal(audioTimeUs(h, 2), h.epochUs + 3 * 40000);
  assert.equal(load('sample_default')[0].version, 2);
  assert.equal(load('sample_default')[0].audio, null);
});

test('format 3: a message holds audio packets, then one more; cuts and bad lengths are errors', () => {
  const a = (n, len) => [0x20 | (n & 31), n >> 5, len, ...Array.from({ length: len }, (_, i) => i)];
  const face = [0x83, 0x20, 0xaa];
  const msg = new Uint8Array([...a(70, 5), ...a(71, 200 - 128 + 0), ...face]);
  const parts = parseMessage(msg);
  assert.deepEqual(parts.map((p) => p.type), ['audio', 'audio', 'frame']);
  assert.deepEqual(parts.map((p) => p.index ?? p.seq), [70, 71, 3]);
  assert.equal(parts[1].data.length, 72);
  // A 2-byte length varint (200), and the relay's stream-id prefix.
  const big = new Uint8Array([0x21, 0, 0xc8, 0x01, ...new Array(200).fill(7)]);
  assert.equal(parsePacket(big).data.length, 200);
  const relayed = parseRelayMessage(new Uint8Array([0, 0, 0, 9, ...msg]));
  assert.equal(relayed.id, 9);
  assert.equal(relayed.packets.length, 3);
  assert.equal(relayed.packet.type, 'frame');
  for (let cut = 1; cut < 16; cut++) {
    if (cut !== 8) assert.throws(() => parseMessage(msg.subarray(0, cut)), DecodeError, `cut ${cut}`);
  }
  assert.throws(() => parsePacket(new Uint8Array([0x21, 0, 0])), /audio packet of 0 bytes/);
  assert.throws(() => parsePacket(new Uint8Array([0x21, 0, 0x80, 0x0a, 1])), /1280 bytes/);
  assert.throws(() => parsePacket(new Uint8Array([0x21, 0, 1, 9, 9])), /trailing/);
  assert.throws(() => parsePacket(new Uint8Array([0x21, 0xff, 0xff, 0xff, 0x7f, 1, 9])), /exceeds 32 bits/);
  assert.throws(() => parseMessage(new Uint8Array([])), /empty/);
});
