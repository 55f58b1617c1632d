// The page draws appearance patches as the native receiver does (issue 29
// item 4), in real Chromium: a stream with patches sent through a real
// relay, the page's texture render of a frame where its bank draws a patch
// against `salam render --texture` of the same stream with and without the
// patches, over the pixels the patches change; and a page that joins late
// gets the whole bank from the relay.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { copyFileSync, existsSync, writeFileSync, mkdirSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { salam, salamBin, ROOT, tmp } from './salam.js';
import { why, OUT, waitFor, launch } from './chromium.js';

const CLIP = join(ROOT, '../shared/data/real/lp_d14');
const skip = why || (existsSync(CLIP) ? '' : '../shared/data/real/lp_d14 is missing');
const OPTS = skip ? { skip } : {};
if (skip && process.env.CI) test('patch test prerequisites', () => assert.fail(skip));

const children = new Set();
const scratch = [];
let ctx = null;
let port = 0;
let d = '';
/** The first test's stream and its bank (slots held at its end). */
let clipWith = '';
let slots = 0;

function run(args) {
  const p = spawn(salamBin(), args, { stdio: ['ignore', 'pipe', 'pipe'] });
  children.add(p);
  let out = '';
  p.stdout.on('data', (x) => { out += x; });
  p.stderr.on('data', (x) => { out += x; });
  p.output = () => out;
  p.done = new Promise((res) => p.on('exit', (code) => { children.delete(p); res(code); }));
  return p;
}

before(async () => {
  if (skip) return;
  mkdirSync(OUT, { recursive: true });
  d = tmp();
  scratch.push(d);
  const relay = run(['serve', '--addr', '127.0.0.1:0']);
  port = Number((await waitFor(() => relay.output().match(/listening on http:\/\/127\.0\.0\.1:(\d+)/), 20000, 'the relay'))[1]);
  const dir = mkdtempSync(join(tmpdir(), 'salam-chromium-'));
  scratch.push(dir);
  ctx = await launch(dir, { viewport: { width: 900, height: 800 } });
});

after(async () => {
  await ctx?.close().catch(() => {});
  for (const p of children) p.kill('SIGTERM');
  for (const x of scratch) rmSync(x, { recursive: true, force: true });
});

test('the page draws the bank\'s patches as salam render --texture does', OPTS, async () => {
  const withP = join(d, 'patches.salam');
  const without = join(d, 'plain.salam');
  const enc = ['--keyframe', '--no-audio', '--frames-per-packet', '1'];
  salam('encode', CLIP, '--out', withP, '--patches', ...enc);
  salam('encode', CLIP, '--out', without, ...enc);

  const page = await ctx.newPage();
  const logs = [];
  page.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
  await page.goto(`http://127.0.0.1:${port}/room/patches`);
  await waitFor(() => page.evaluate(() => window.salam?.connected()), 10000, 'the page to connect');
  const sender = run(['send', withP, '--server', `ws://127.0.0.1:${port}`, '--room', 'patches']);
  assert.equal(await sender.done, 0, sender.output());
  await waitFor(async () => (await page.evaluate(() => window.salam.streams()[0]?.ended)), 30000, 'the end of the stream');
  await waitFor(async () => (await page.evaluate(() => window.salam.perf()[0]?.textured)), 10000, 'the keyframe');
  const [perf] = await page.evaluate(() => window.salam.perf());
  assert.ok(perf.patches > 0 && perf.badPatches === 0, `bank ${perf.patches} patches, ${perf.badPatches} corrupt`);

  // A frame where the page's bank draws a patch, once every patch is in
  // (salam render's bank grows as the stream goes): the middle of the first run.
  const [s] = await page.evaluate(() => window.salam.streams());
  const bank = await page.evaluate((id) => window.salam.bank(id), s.id);
  clipWith = withP;
  slots = bank.length;
  const allIn = Math.max(...bank.map((e) => e.at));
  const drawn = await page.evaluate(([id, first, n]) => {
    const out = [];
    for (let f = first; f < first + n; f++) if (window.salam.patchesAt(id, f)?.length) out.push(f);
    return out;
  }, [s.id, allIn, s.firstFrame + s.frames - allIn]);
  console.log(`bank ${JSON.stringify(bank)}; drawn at ${drawn}`);
  assert.ok(drawn.length > 0, `the page's bank draws no patch on frames ${allIn}..`);
  let end = 0;
  while (end + 1 < drawn.length && drawn[end + 1] === drawn[end] + 1) end++;
  const frame = drawn[Math.floor(end / 2)];

  const [w, h] = await page.evaluate(([id, f]) => {
    window.pageShot = window.salam.drawFrame(id, f, true);
    return [window.pageShot.width, window.pageShot.height];
  }, [s.id, frame]);
  const png = (file, name) => {
    const out = join(d, name);
    salam('render', file, '--texture', '--size', `${w}x${h}`, '--out', out);
    const file_ = join(out, `${String(frame + 1).padStart(6, '0')}.png`);
    copyFileSync(file_, join(OUT, `patches-native-${name}.png`));
    const b = readFileSync(file_).toString('base64');
    rmSync(out, { recursive: true, force: true });
    return b;
  };
  const diff = await page.evaluate(async ([a64, b64]) => {
    const load = async (b64) => {
      const bytes = Uint8Array.from(atob(b64), (ch) => ch.charCodeAt(0));
      const b = await createImageBitmap(new Blob([bytes], { type: 'image/png' }));
      const c = new OffscreenCanvas(b.width, b.height).getContext('2d');
      c.drawImage(b, 0, 0);
      return c.getImageData(0, 0, b.width, b.height).data;
    };
    const [nat, plain] = [await load(a64), await load(b64)];
    const pg = window.pageShot.data;
    const e = (x, y, i) => (Math.abs(x[i] - y[i]) + Math.abs(x[i + 1] - y[i + 1]) + Math.abs(x[i + 2] - y[i + 2])) / 3;
    let all = 0, mask = 0, withP = 0, withoutP = 0, natives = 0;
    for (let i = 0; i < pg.length; i += 4) {
      all += e(pg, nat, i);
      // The pixels the patches change in the native render.
      if (e(nat, plain, i) > 0) {
        mask++;
        withP += e(pg, nat, i);
        withoutP += e(pg, plain, i);
        natives += e(nat, plain, i);
      }
    }
    const n = pg.length / 4;
    const c = new OffscreenCanvas(window.pageShot.width, window.pageShot.height);
    c.getContext('2d').putImageData(window.pageShot, 0, 0);
    const blob = await c.convertToBlob({ type: 'image/png' });
    const shot = btoa(Array.from(new Uint8Array(await blob.arrayBuffer()), (x) => String.fromCharCode(x)).join(''));
    return { shot, mean: all / n, maskPixels: mask, maskVsNative: withP / mask, maskVsNoPatches: withoutP / mask, nativePatchEffect: natives / mask };
  }, [png(withP, 'with'), png(without, 'without')]);
  writeFileSync(join(OUT, 'patches-page.png'), Buffer.from(diff.shot, 'base64'));
  delete diff.shot;
  console.log(`frame ${frame}, page vs salam render --texture: ${JSON.stringify(diff)}`);
  assert.ok(diff.maskPixels >= 100, `the patches change ${diff.maskPixels} pixels of frame ${frame}`);
  // Two rasterisers, two JPEG decoders: a few grey levels apart, as the
  // page test's whole-frame bound; over the patches' pixels the page is
  // far nearer the render with them than the one without.
  assert.ok(diff.mean < 4, JSON.stringify(diff));
  assert.ok(diff.maskVsNative < 4, JSON.stringify(diff));
  assert.ok(diff.maskVsNoPatches > 2 * diff.maskVsNative, JSON.stringify(diff));
  assert.ok(!logs.length, logs.join('\n'));
});

test('a page that joins late gets the bank from the relay', OPTS, async (t) => {
  if (!clipWith) return t.skip('the first test made no stream');
  const sender = run(['send', clipWith, '--server', `ws://127.0.0.1:${port}`, '--room', 'late', '--loop', '--max-rate', '100']);
  // A lap (300 frames at 100 fps) and more: every patch went by before the page came.
  await new Promise((r) => setTimeout(r, 5000));
  const page = await ctx.newPage();
  await page.goto(`http://127.0.0.1:${port}/room/late`);
  await waitFor(async () => (await page.evaluate(() => window.salam?.perf()[0]?.patches)) === slots, 20000, `${slots} patches in the late page's bank`);
  const [perf] = await page.evaluate(() => window.salam.perf());
  assert.equal(perf.badPatches, 0);
  sender.kill('SIGTERM');
});
