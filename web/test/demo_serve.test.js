// `salam demo --serve` in real Chromium (Debian's, driven by playwright-core):
// the demo runs, prints the viewer's URL, keeps the relay up and replays the
// sample in a loop; the page must show it playing in texture mode
// (screenshot), the one stream must go on past the clip's end, and SIGINT must stop the demo, its
// sender and its relay (exit 0, the port closed). Screenshot:
// $SALAM_WEB_OUT/demo-serve.png and, once the photo is in, demo-serve-steady.png
// (default target/web-test).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdirSync, mkdtempSync, rmSync } from 'node:fs';
import { connect } from 'node:net';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { salamBin, ROOT, tmp } from './salam.js';
import { why, OUT, sleep, waitFor, launch } from './chromium.js';

const portOpen = (port) => new Promise((res) => {
  const s = connect(port, '127.0.0.1');
  s.on('connect', () => { s.destroy(); res(true); });
  s.on('error', () => res(false));
});

if (why && process.env.CI) test('demo --serve prerequisites', () => assert.fail(why));

test('salam demo --serve plays in the browser and stops on SIGINT', why ? { skip: why } : {}, async () => {
  mkdirSync(OUT, { recursive: true });
  const out = tmp();
  const userDataDir = mkdtempSync(join(tmpdir(), 'salam-chromium-'));
  // From the repository root, where the bundled sample is.
  const demo = spawn(salamBin(), ['demo', '--serve', '--out', out], { cwd: ROOT, stdio: ['ignore', 'pipe', 'pipe'] });
  let log = '';
  demo.stdout.on('data', (d) => { log += d; });
  demo.stderr.on('data', (d) => { log += d; });
  const exited = new Promise((res) => demo.on('exit', (code, signal) => res({ code, signal })));
  let browser = null;
  try {
    const url = await waitFor(() => log.match(/viewer at (http:\/\/127\.0\.0\.1:(\d+)\/room\/demo)/), 240000, `the viewer URL (log: ${log})`);
    const port = Number(url[2]);
    browser = await launch(userDataDir);

    const page = await browser.newPage();
    const logs = [];
    page.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
    await page.goto(url[1]);
    const streams = () => page.evaluate(() => window.salam?.streams() ?? []);
    // Mid-clip (the sample is 90 frames at 25 fps) and in texture mode
    // (the keyframe's pieces ride behind the frame packets).
    const first = await waitFor(async () => {
      const perf = await page.evaluate(() => window.salam.perf());
      return (await streams()).find((s) => s.frames >= 40 && perf.some((p) => p.id === s.id && p.textured && p.renders > 10));
    }, 30000, 'a textured replay');
    await page.screenshot({ path: join(OUT, 'demo-serve.png') });
    // The overlay tells the stream's costs apart: the FAPs, the photo, the wire.
    const overlay = await page.evaluate(() => document.querySelector('pre.stats')?.textContent ?? '');
    assert.match(overlay, /payload [\d.]+ kbit\/s {2}photo [\d.]+ kbit\/s \([\d.]+ kB once\)/, overlay);
    assert.match(overlay, /wire [\d.]+ kbit\/s {2}[\d.]+ pkt\/s/, overlay);
    // The loop: the same stream goes on past the clip's 90 frames, and its
    // keyframe came once (the relay keeps it for later viewers), not once a pass.
    const later = await waitFor(async () => (await streams()).find((s) => s.id === first.id && s.frames > 100 && !s.ended), 20000, 'the second pass');
    assert.ok(later.keyframeBytes > 1000 && later.keyframeTotal === later.keyframeBytes, JSON.stringify(later));
    assert.ok(later.payloadKbps > 0 && later.payloadKbps < later.wireKbps, JSON.stringify(later));
    // Past the photo: what the call costs from then on (demo-serve-steady.png).
    await waitFor(async () => (await streams()).find((s) => s.id === first.id && s.keyframeKbps === 0), 10000, 'the photo out of the rate window');
    await page.screenshot({ path: join(OUT, 'demo-serve-steady.png') });
    assert.equal((await streams()).length, 1, 'one stream in the room');
    // The sample's voice plays (headless Chromium needs no gesture; a click is given anyway).
    await page.mouse.click(5, 5);
    const voice = await waitFor(async () => {
      const p = await page.evaluate((id) => window.salam.playout(id), first.id);
      return p && p.running && p.audioPackets > 0 && p.avPerSecond.length > 0 && p;
    }, 20000, 'the voice playing');
    assert.ok(voice.avPerSecond.every(([, ms]) => ms <= 40), JSON.stringify(voice));
    assert.ok(!logs.length, logs.join('\n'));
    await page.close();
    demo.kill('SIGINT');
    const { code, signal } = await Promise.race([exited, sleep(10000).then(() => ({ code: 'timeout' }))]);
    assert.equal(code, 0, `salam demo --serve after SIGINT: ${code} ${signal}\n${log}`);
    assert.match(log, /stopped the sender and the relay/);
    assert.equal(await portOpen(port), false, 'the relay is down');
  } finally {
    await browser?.close();
    if (demo.exitCode === null) demo.kill('SIGKILL');
    rmSync(out, { recursive: true, force: true });
    rmSync(userDataDir, { recursive: true, force: true });
  }
});
