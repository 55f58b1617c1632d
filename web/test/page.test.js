// What the viewer sees (issue 29), in real Chromium: the canvas draws at
// its tile's device-pixel size; a tile fits the window (its picture, name
// and "stream ended" on screen at 1280×720 and on a 390×844 phone page);
// the badge stops saying "connected" once the stream has ended; the mode
// control shows the mode drawn (the cartoon, disabled, while there is no
// photo); the cartoon wears the keyframe's tones as `salam mesh` computes
// them; and the page's texture render of a frame is `salam render`'s.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { salam, salamBin, ROOT, tmp } from './salam.js';
import { why, OUT, waitFor, launch } from './chromium.js';

const OPTS = why ? { skip: why } : {};
if (why && process.env.CI) test('page test prerequisites', () => assert.fail(why));

const children = new Set();
const scratch = [];
let relay = null;
let port = 0;
let withKey = '';
let noKey = '';
let d = '';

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
  if (why) return;
  mkdirSync(OUT, { recursive: true });
  const real = join(ROOT, '../shared/data/real/lp_d13');
  if (!existsSync(real) && process.env.CI) throw new Error('../shared/data/real/lp_d13 is missing');
  // A colour clip where the shared data is (the bundled sample is grey).
  const src = existsSync(real) ? real : join(ROOT, 'data/sample/speech_salam');
  d = tmp();
  scratch.push(d);
  withKey = join(d, 'key.salam');
  noKey = join(d, 'nokey.salam');
  salam('encode', src, '--out', withKey, '--keyframe', '--frames-per-packet', '1');
  salam('encode', join(ROOT, 'data/sample/speech_salam/fcp_gt.json'), '--out', noKey, '--frames-per-packet', '1');
  relay = run(['serve', '--addr', '127.0.0.1:0']);
  port = Number((await waitFor(() => relay.output().match(/listening on http:\/\/127\.0\.0\.1:(\d+)/), 20000, 'the relay'))[1]);
});

after(async () => {
  // A failed assert leaves its browser open: close every one here.
  for (const c of contexts) await c.close().catch(() => {});
  for (const p of children) p.kill('SIGTERM');
  for (const x of scratch) rmSync(x, { recursive: true, force: true });
});

const contexts = new Set();
async function browser(extra) {
  const dir = mkdtempSync(join(tmpdir(), 'salam-chromium-'));
  scratch.push(dir);
  const ctx = await launch(dir, extra);
  contexts.add(ctx);
  return ctx;
}

/** A page in `room`, then `file` sent there; resolves once the page has every frame. */
async function call(ctx, room, file) {
  const page = await ctx.newPage();
  const logs = [];
  page.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
  page.logs = logs;
  await page.goto(`http://127.0.0.1:${port}/room/${room}`);
  await waitFor(() => page.evaluate(() => window.salam?.connected()), 10000, 'the page to connect');
  const sender = run(['send', file, '--server', `ws://127.0.0.1:${port}`, '--room', room]);
  assert.equal(await sender.done, 0, sender.output());
  await waitFor(async () => (await page.evaluate(() => window.salam.streams()[0]?.ended)), 20000, 'the end of the stream');
  return page;
}

const inside = (b, vw, vh) => b && b.x >= 0 && b.y >= 0 && b.x + b.width <= vw + 0.5 && b.y + b.height <= vh + 0.5;

for (const [vw, vh, dpr] of [[1280, 720, 1], [390, 844, 2]]) {
  test(`at ${vw}×${vh} (×${dpr}) the tile fits, the canvas is device-pixel sized, and the badge says the stream ended`, OPTS, async () => {
    const ctx = await browser({ viewport: { width: vw, height: vh }, deviceScaleFactor: dpr });
    const page = await call(ctx, `fit${vw}`, withKey);
    await waitFor(async () => (await page.evaluate(() => window.salam.perf()[0]?.drawnTextured)), 10000, 'the texture');
    await page.screenshot({ path: join(OUT, `page-${vw}x${vh}.png`) });
    for (const sel of ['.tile canvas', '.tile .name', '.tile .state']) {
      const b = await page.locator(sel).boundingBox();
      assert.ok(inside(b, vw, vh), `${sel} at ${JSON.stringify(b)} is not inside ${vw}×${vh}`);
    }
    assert.equal(await page.textContent('.tile .state'), 'stream ended');
    const [css, buf] = await page.evaluate(() => {
      const c = document.querySelector('.tile canvas');
      const r = c.getBoundingClientRect();
      return [[r.width * devicePixelRatio, r.height * devicePixelRatio], [c.width, c.height]];
    });
    assert.ok(Math.abs(buf[0] - css[0]) <= 1 && Math.abs(buf[1] - css[1]) <= 1, `canvas ${buf} for a ${css} device-pixel box`);
    const badge = await page.textContent('#conn');
    assert.notEqual(badge, 'connected');
    assert.equal(badge, 'stream ended');
    assert.ok(!page.logs.length, page.logs.join('\n'));
  });
}

test('the mode control shows the mode drawn; the cartoon wears the keyframe\'s tones', OPTS, async () => {
  const ctx = await browser();
  const bare = await call(ctx, 'nokey', noKey);
  await waitFor(async () => (await bare.evaluate(() => window.salam.perf()[0]?.renders)) > 0, 10000, 'a render');
  assert.equal(await bare.isChecked('#cartoon'), true, 'no photo: the cartoon is drawn and the control says so');
  assert.equal(await bare.isDisabled('#cartoon'), true);
  await bare.close();

  const page = await call(ctx, 'key', withKey);
  await waitFor(async () => (await page.evaluate(() => window.salam.perf()[0]?.drawnTextured)), 10000, 'the texture');
  assert.equal(await page.isChecked('#cartoon'), false, 'texture drawn, control unchecked');
  await page.click('#cartoon');
  await waitFor(async () => !(await page.evaluate(() => window.salam.perf()[0].drawnTextured)), 5000, 'the cartoon');
  assert.equal(await page.isChecked('#cartoon'), true);
  await page.screenshot({ path: join(OUT, 'page-cartoon-tones.png') });
  const got = (await page.evaluate(() => window.salam.perf()[0].palette));
  salam('mesh', withKey, '--out', join(d, 'mesh.json'), '--every', '1000', '--adversarial', '0');
  const want = JSON.parse(readFileSync(join(d, 'mesh.json'), 'utf8')).palette;
  assert.ok(Array.isArray(want) && Array.isArray(got), `palettes ${JSON.stringify(want)} / ${JSON.stringify(got)}`);
  const worst = Math.max(...want.flatMap((c, r) => c.map((v, k) => Math.abs(v - got[r][k]))));
  assert.ok(worst <= 6, `page palette ${JSON.stringify(got)} vs salam mesh ${JSON.stringify(want)}`);
  await page.click('#cartoon');
});

test('the page\'s texture render of a frame is salam render\'s', OPTS, async () => {
  const ctx = await browser({ viewport: { width: 900, height: 800 } });
  const page = await call(ctx, 'same', withKey);
  await waitFor(async () => (await page.evaluate(() => window.salam.perf()[0]?.drawnTextured)), 10000, 'the texture');
  const [s] = await page.evaluate(() => window.salam.streams());
  const frame = Math.min(40, s.frames - 1);
  // The page's picture first: an ended stream's tile goes after 20 s.
  const [ok, w, h] = await page.evaluate(([id, f]) => {
    window.pageShot = window.salam.drawFrame(id, f, true);
    return [!!window.pageShot, window.pageShot?.width, window.pageShot?.height];
  }, [s.id, frame]);
  assert.ok(ok, `frame ${frame} not drawn`);
  const out = join(d, 'native');
  salam('render', withKey, '--texture', '--size', `${w}x${h}`, '--out', out);
  const png = readFileSync(join(out, `${String(frame + 1).padStart(6, '0')}.png`)).toString('base64');
  const diff = await page.evaluate(async (b64) => {
    // The page's CSP allows no data: images: decode the PNG from its bytes.
    const bytes = Uint8Array.from(atob(b64), (ch) => ch.charCodeAt(0));
    const b = await createImageBitmap(new Blob([bytes], { type: 'image/png' }));
    const a = window.pageShot;
    if (a.width !== b.width || a.height !== b.height) return { size: [a.width, a.height, b.width, b.height] };
    const c = new OffscreenCanvas(b.width, b.height).getContext('2d');
    c.drawImage(b, 0, 0);
    const [pa, pb] = [a.data, c.getImageData(0, 0, b.width, b.height).data];
    let sum = 0, far = 0;
    for (let i = 0; i < pa.length; i += 4) {
      const e = Math.abs(pa[i] - pb[i]) + Math.abs(pa[i + 1] - pb[i + 1]) + Math.abs(pa[i + 2] - pb[i + 2]);
      sum += e / 3;
      if (e > 90) far++;
    }
    return { mean: sum / (pa.length / 4), far: far / (pa.length / 4) };
  }, png);
  assert.ok(!diff.size, `sizes ${diff.size}`);
  // The same mesh and keyframe through two rasterisers and two JPEG decoders:
  // a few grey levels apart on average, and almost no pixel far off.
  assert.ok(diff.mean < 4 && diff.far < 0.01, JSON.stringify(diff));
  console.log(`page vs salam render: ${JSON.stringify(diff)}`);
  rmSync(out, { recursive: true, force: true });
});
