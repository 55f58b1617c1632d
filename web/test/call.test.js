// A two-way call (issue 31): a real relay (salam serve), two `salam call`
// processes publishing the real clips that have speech (meta.json says so)
// from their frames and audio.wav, and headless Chromium on each call's
// printed page. Each page must decode the OTHER party only: its face within
// 1e-3 px of `salam decode` of what that call sent (--record), its voice
// against libopus's decode of the same packets at SNR ≥ 40 dB, and the
// face it draws within ±40 ms of the voice it plays, every second. Ctrl-C
// (SIGINT) on one call must end it cleanly and its stream on the other page.
// Needs ../shared/data/real (skipped without it, a failure under CI).
import { test, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { existsSync, readFileSync, readdirSync, rmSync } from 'node:fs';
import { join } from 'node:path';
import { salam, salamBin, ROOT, tmp } from './salam.js';
import { why, sleep, waitFor, launch } from './chromium.js';

const real = join(ROOT, '../shared/data/real');

/** The real clips whose sound is the speaker's voice, by their meta.json. */
function speechClips() {
  if (!existsSync(real)) return [];
  return readdirSync(real).sort().filter((c) => {
    const meta = join(real, c, 'meta.json');
    if (!existsSync(join(real, c, 'audio.wav')) || !existsSync(meta)) return false;
    return /speech/i.test(JSON.parse(readFileSync(meta, 'utf8')).audio ?? '');
  });
}

const clips = speechClips();
const skip = why || (clips.length < 2 ? `fewer than two clips with speech under ${real}` : '');
if (skip && process.env.CI) test('call test prerequisites', () => assert.fail(skip));
if (skip) console.log(`skipped: ${skip}`);

function readWav(path) {
  const b = readFileSync(path);
  const data = b.indexOf('data', 12, 'latin1');
  const n = b.readUInt32LE(data + 4) / 2;
  return Int16Array.from({ length: n }, (_, i) => b.readInt16LE(data + 8 + 2 * i));
}

/** A child process whose output is kept, and that dies with the test. */
function run(args) {
  const p = spawn(salamBin(), args, { stdio: ['ignore', 'pipe', 'pipe'] });
  p.out = '';
  p.err = '';
  p.stdout.on('data', (d) => { p.out += d; });
  p.stderr.on('data', (d) => { p.err += d; });
  p.exited = new Promise((res) => p.on('exit', (code, signal) => res({ code, signal })));
  procs.push(p);
  return p;
}

const procs = [];
const dirs = [];
after(() => {
  for (const p of procs) if (p.exitCode === null && p.signalCode === null) p.kill('SIGKILL');
  dirs.forEach((d) => rmSync(d, { recursive: true, force: true }));
});

test('two salam calls see and hear each other through a relay, lips on the voice', { skip: skip || false, timeout: 150000 }, async () => {
  const d = tmp();
  dirs.push(d);
  const serve = run(['serve', '--addr', '127.0.0.1:0']);
  const addr = (await waitFor(() => serve.out.match(/listening on http:\/\/(\S+)/), 20000, 'the relay'))[1];
  const profile = tmp();
  dirs.push(profile);
  const browser = await launch(profile);
  try {
    // Each call's page, opened at the address the call will print (checked
    // below) before the calls start, so each page has the other from its first packet.
    const party = [];
    for (const [k, clip] of clips.slice(0, 2).entries()) {
      const name = `p${k}-${clip}`;
      const page = await browser.newPage();
      const errors = [];
      page.on('pageerror', (e) => errors.push(e.message));
      const url = `http://${addr}/room/call#me=${name}`;
      await page.goto(url);
      await page.mouse.click(5, 5); // the gesture that unmutes
      party.push({ name, clip, url, rec: join(d, `${name}.salam`), page, errors });
    }
    for (const p of party) {
      p.call = run(['call', '--server', `ws://${addr}`, '--room', 'call', '--name', p.name,
        '--camera', join(real, p.clip), '--mic', join(real, p.clip, 'audio.wav'), '--record', p.rec]);
    }
    for (const p of party) {
      const printed = (await waitFor(() => p.call.out.match(/^page (\S+)$/m), 60000, `${p.name}'s page (${p.call.err})`))[1];
      assert.equal(printed, p.url, 'the page the call prints');
    }
    const [a, b] = party;
    const other = (p) => (p === a ? b : a);
    const streamOf = async (p) => (await p.page.evaluate(() => window.salam.streams())).find((s) => s.name === other(p).name);
    for (const p of party) await waitFor(async () => (await streamOf(p))?.frames > 25, 30000, `${p.name}'s page decoding ${other(p).name}`);
    // Ctrl-C on the first call 4 s in: it leaves cleanly, the other page sees it go.
    await sleep(3000);
    a.call.kill('SIGINT');
    const left = await Promise.race([a.call.exited, sleep(15000).then(() => ({ code: 'timeout' }))]);
    assert.equal(left.code, 0, `${a.name} after SIGINT: ${JSON.stringify(left)}\n${a.call.err}`);
    assert.match(a.call.err, /left room call/);
    await waitFor(async () => (await streamOf(b))?.ended, 10000, `${b.name}'s page seeing ${a.name} end`);
    const done = await Promise.race([b.call.exited, sleep(30000).then(() => ({ code: 'timeout' }))]);
    assert.equal(done.code, 0, `${b.name}: ${JSON.stringify(done)}\n${b.call.err}`);
    await waitFor(async () => (await streamOf(a))?.ended, 10000, `${a.name}'s page seeing ${b.name} end`);

    for (const p of party) {
      const o = other(p);
      const st = await streamOf(p);
      const all = await p.page.evaluate(() => window.salam.streams());
      assert.equal(all.length, 1, `${p.name}'s page shows only the other party: ${JSON.stringify(all)}`);
      // The face: what the other call sent, decoded natively.
      salam('decode', o.rec, '--out', `${o.rec}.json`, '--voice', `${o.rec}.wav`, '--voice-rate', '48000');
      const want = JSON.parse(readFileSync(`${o.rec}.json`, 'utf8')).frames;
      const got = await p.page.evaluate(({ id, n }) => Array.from({ length: n }, (_, f) => window.salam.fcps(id, f)), { id: st.id, n: want.length });
      let compared = 0;
      let worst = 0;
      want.forEach((w, f) => {
        if (!got[f]) return;
        compared++;
        Object.entries(w).forEach(([i, q]) => {
          const g = got[f][i];
          worst = Math.max(worst, Math.abs(g[0] - q[0]), Math.abs(g[1] - q[1]));
        });
      });
      assert.ok(compared >= 50, `${p.name}: only ${compared} of ${o.name}'s ${want.length} frames decoded`);
      assert.ok(worst <= 1e-3, `${p.name}: FCPs of ${o.name} off by ${worst} px`);
      // The voice: WebCodecs' decode against libopus's, over the whole track.
      const ref = readWav(`${o.rec}.wav`);
      const v = await p.page.evaluate((id) => window.salam.voice(id), st.id);
      assert.ok(v && v.rate === 48000 && v.errors === 0, JSON.stringify(v && { rate: v.rate, errors: v.errors }));
      const from = 0;
      assert.equal(v.samples.length, ref.length, `${p.name}: ${o.name}'s voice track ends where the native one does`);
      const to = ref.length;
      assert.ok(to > 48000 * 3, `${p.name}: ${to / 48000} s of ${o.name}'s voice`);
      let sig = 0;
      let err = 0;
      for (let i = from; i < to; i++) {
        sig += ref[i] ** 2;
        err += (ref[i] - v.samples[i]) ** 2;
      }
      const snr = err === 0 ? Infinity : 10 * Math.log10(sig / err);
      // A/V: the face drawn against the voice heard, every second the voice played.
      const pl = await p.page.evaluate((id) => window.salam.playout(id), st.id);
      const worstAv = Math.max(...pl.avPerSecond.map((x) => x[1]));
      console.log(`${p.name} <- ${o.name}: ${compared} frames, FCPs within ${worst.toExponential(1)} px; voice SNR ${snr.toFixed(1)} dB over ${(to / 48000).toFixed(1)} s; A/V max ${worstAv.toFixed(1)} ms over ${pl.avPerSecond.length} s; heard ${pl.latencyMs.toFixed(0)} ms after capture; rebuffers ${pl.rebuffers}, shrinks ${pl.shrinks}, late audio ${pl.lateAudio}`);
      assert.ok(snr >= 40, `${p.name}: ${o.name}'s voice at SNR ${snr.toFixed(1)} dB`);
      assert.ok(pl.running, 'the page was unmuted');
      assert.ok(pl.avPerSecond.length >= 3, `${p.name}: voice heard in only ${pl.avPerSecond.length} s: ${JSON.stringify(pl)}`);
      for (const [sec, ms] of pl.avPerSecond) assert.ok(ms <= 40, `${p.name}: A/V offset ${ms.toFixed(1)} ms in second ${sec}: ${JSON.stringify(pl.avPerSecond)}`);
      // Lip sync end to end: mouth against voice in what was sent (tracked
      // live, coded, the voice as sent, and decoded as this page did) at the
      // source's lag, within a frame.
      const ls = JSON.parse(salam('bench', 'lipsync', join(real, o.clip), '--stream', o.rec, '--json')).clips[0];
      console.log(`${o.name} lip sync: source lag ${ls.source_lag_frames} frames, sent ${ls.decoded_lag_frames}`);
      assert.ok(Math.abs(ls.decoded_lag_frames - ls.source_lag_frames) <= 1, JSON.stringify(ls));
      const overlay = await p.page.evaluate(() => document.querySelector('pre.stats')?.textContent ?? '');
      assert.match(overlay, /voice (-?\d+ dBFS|silent) {2}buffer \d+ ms {2}A\/V /, overlay);
      assert.deepEqual(p.errors, []);
    }
  } finally {
    await browser.close();
    serve.kill('SIGTERM');
  }
});

test('a salam call and a page that only views: face and voice, and how long after capture the voice is heard', { skip: skip || false, timeout: 90000 }, async () => {
  const d = tmp();
  dirs.push(d);
  const clip = clips[0];
  const serve = run(['serve', '--addr', '127.0.0.1:0']);
  const addr = (await waitFor(() => serve.out.match(/listening on http:\/\/(\S+)/), 20000, 'the relay'))[1];
  const profile = tmp();
  dirs.push(profile);
  const browser = await launch(profile);
  try {
    const page = await browser.newPage();
    await page.goto(`http://${addr}/room/solo`); // no #me: a viewer only, who sees everyone
    await page.mouse.click(5, 5);
    const rec = join(d, 'solo.salam');
    const call = run(['call', '--server', `ws://${addr}`, '--room', 'solo', '--name', clip,
      '--camera', join(real, clip), '--mic', join(real, clip, 'audio.wav'), '--record', rec]);
    // The delay while the voice plays, sampled twice a second: capture → heard.
    const delays = [];
    let st = null;
    while (call.exitCode === null) {
      await sleep(500);
      st = (await page.evaluate(() => window.salam.streams()))[0] ?? st;
      const pl = st && (await page.evaluate((id) => window.salam.playout(id), st.id));
      if (pl && pl.running && Number.isFinite(pl.avMs)) delays.push(pl.latencyMs);
    }
    assert.equal((await call.exited).code, 0, call.err);
    await waitFor(async () => (await page.evaluate(() => window.salam.streams()))[0]?.ended, 10000, 'the stream to end');
    salam('decode', rec, '--out', `${rec}.json`, '--voice', `${rec}.wav`, '--voice-rate', '48000');
    const want = JSON.parse(readFileSync(`${rec}.json`, 'utf8')).frames;
    const got = await page.evaluate(({ id, n }) => Array.from({ length: n }, (_, f) => window.salam.fcps(id, f)), { id: st.id, n: want.length });
    let worst = 0;
    want.forEach((w, f) => Object.entries(w).forEach(([i, q]) => {
      worst = Math.max(worst, Math.abs(got[f][i][0] - q[0]), Math.abs(got[f][i][1] - q[1]));
    }));
    assert.ok(worst <= 1e-3, `FCPs off by ${worst} px`);
    const ref = readWav(`${rec}.wav`);
    const v = await page.evaluate((id) => window.salam.voice(id), st.id);
    assert.equal(v.samples.length, ref.length);
    let sig = 0;
    let err = 0;
    ref.forEach((x, i) => { sig += x ** 2; err += (x - v.samples[i]) ** 2; });
    const snr = err === 0 ? Infinity : 10 * Math.log10(sig / err);
    assert.ok(snr >= 40, `voice SNR ${snr.toFixed(1)} dB`);
    const pl = await page.evaluate((id) => window.salam.playout(id), st.id);
    for (const [sec, ms] of pl.avPerSecond) assert.ok(ms <= 40, `A/V ${ms} ms in second ${sec}`);
    delays.sort((a, b) => a - b);
    const q = (p) => delays[Math.round((delays.length - 1) * p)];
    console.log(`view-only page <- ${clip}: ${want.length} frames within ${worst.toExponential(1)} px, voice SNR ${snr.toFixed(1)} dB; capture -> heard while speaking: min ${q(0).toFixed(0)} ms, median ${q(0.5).toFixed(0)} ms, max ${q(1).toFixed(0)} ms over ${delays.length} samples; rebuffers ${pl.rebuffers}, shrinks ${pl.shrinks}`);
    assert.ok(delays.length >= 4, `the voice was heard in only ${delays.length} samples`);
  } finally {
    await browser.close();
    serve.kill('SIGTERM');
  }
});
