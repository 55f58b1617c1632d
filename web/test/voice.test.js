// The voice in real Chromium: WebCodecs' AudioDecoder (Opus) in web/voice.js
// decodes st_aoc's voice (salam encode takes its audio.wav) to what
// `salam decode --voice` writes natively: SNR ≥ 40 dB over the whole track.
// Needs ../shared/data/real/st_aoc (skipped without it, a failure under CI).
import { test, after } from 'node:test';
import assert from 'node:assert/strict';
import { existsSync, readFileSync, rmSync } from 'node:fs';
import { createServer } from 'node:http';
import { join, normalize } from 'node:path';
import { salam, ROOT, tmp } from './salam.js';
import { why, launch } from './chromium.js';

const clipDir = join(ROOT, '../shared/data/real/st_aoc');
const skip = why || (!existsSync(join(clipDir, 'audio.wav')) ? `${clipDir}/audio.wav is missing` : '');
if (skip && process.env.CI) test('voice test prerequisites', () => assert.fail(skip));

/** Mono 16-bit PCM of a WAV as hound writes it (44-byte header). */
function readWav(path) {
  const b = readFileSync(path);
  assert.equal(b.toString('latin1', 0, 4), 'RIFF');
  const data = b.indexOf('data', 12, 'latin1');
  const n = b.readUInt32LE(data + 4) / 2;
  return Int16Array.from({ length: n }, (_, i) => b.readInt16LE(data + 8 + 2 * i));
}

const dirs = [];
after(() => dirs.forEach((d) => rmSync(d, { recursive: true, force: true })));

test('the page decodes the voice as salam decode does (SNR ≥ 40 dB)', { skip: skip || false, timeout: 120000 }, async () => {
  const d = tmp();
  dirs.push(d);
  const file = join(d, 'clip.salam');
  salam('encode', join(clipDir, 'landmarks_ref.json'), '--out', file);
  // Chromium's AudioDecoder gives Opus at 48 kHz: libopus decodes the reference at that rate too.
  salam('decode', file, '--out', join(d, 'ref.json'), '--voice', join(d, 'ref.wav'), '--voice-rate', '48000');
  const want = readWav(join(d, 'ref.wav'));
  const web = join(ROOT, 'web');
  const server = createServer((req, res) => {
    const path = new URL(req.url, 'http://x').pathname;
    if (path === '/clip.salam') return res.end(readFileSync(file));
    if (path === '/') return res.end('<!doctype html><title>voice</title>');
    const f = normalize(join(web, path));
    if (!f.startsWith(web) || !existsSync(f)) {
      res.writeHead(404);
      return res.end();
    }
    res.writeHead(200, { 'content-type': f.endsWith('.js') ? 'text/javascript' : 'application/octet-stream' });
    res.end(readFileSync(f));
  });
  await new Promise((r) => server.listen(0, '127.0.0.1', r));
  const ctx = await launch(tmp());
  try {
    const page = await ctx.newPage();
    await page.goto(`http://127.0.0.1:${server.address().port}/`);
    const got = await page.evaluate(async () => {
      const { readContainer } = await import('/envelope.js');
      const { VoiceTrack, voiceSupported } = await import('/voice.js');
      const packets = readContainer(new Uint8Array(await (await fetch('/clip.salam')).arrayBuffer()));
      const h = packets[0];
      if (!(await voiceSupported(h.audio))) return { error: 'AudioDecoder cannot decode opus here' };
      const t = new VoiceTrack(h.audio);
      for (const p of packets) if (p.type === 'audio') t.add(p);
      await t.flush();
      return { samples: Array.from(t.samples(), (v) => Math.round(v * 32768)), errors: t.errors, rate: t.rate, packets: packets.filter((p) => p.type === 'audio').length };
    });
    assert.ok(!got.error, got.error);
    assert.equal(got.rate, 48000, 'WebCodecs decodes Opus at 48 kHz');
    assert.equal(got.errors, 0);
    assert.ok(got.packets > 60, `${got.packets} audio packets`);
    assert.equal(got.samples.length, want.length, 'the track ends where the native one does');
    let sig = 0;
    let err = 0;
    for (let i = 0; i < want.length; i++) {
      sig += want[i] ** 2;
      err += (want[i] - got.samples[i]) ** 2;
    }
    const snr = err === 0 ? Infinity : 10 * Math.log10(sig / err);
    console.log(`browser voice vs salam decode --voice: SNR ${snr.toFixed(1)} dB over ${want.length} samples`);
    assert.ok(snr >= 40, `SNR ${snr.toFixed(1)} dB`);
  } finally {
    await ctx.close();
    server.close();
  }
});
