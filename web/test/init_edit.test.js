// `salam init --edit` in real Chromium (Debian's, via playwright-core): the
// page shows the frame and the 29 points; one point is dragged with the
// mouse, Save is pressed, and the file on disk must hold exactly that point
// moved and the other 28 as `salam init` found them.
import { test, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { salamBin, ROOT, CHROMIUM, browserPrereqs } from './salam.js';

const { playwright, why } = await browserPrereqs();
const OUT = process.env.SALAM_WEB_OUT || join(ROOT, 'target/web-test');
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const scratch = [];
let editor = null;
let browser = null;

after(async () => {
  await browser?.close();
  if (editor && editor.exitCode === null) editor.kill('SIGTERM');
  for (const d of scratch) rmSync(d, { recursive: true, force: true });
});

if (why && process.env.CI) test('init --edit prerequisites', () => assert.fail(why));

test('init --edit: drag point 22, save, the file has it', why ? { skip: why } : {}, async () => {
  const d = mkdtempSync(join(tmpdir(), 'salam-edit-'));
  scratch.push(d);
  const out = join(d, 'face.json');
  const seq = join(ROOT, 'data/sample/speech_salam');
  editor = spawn(salamBin(), ['init', seq, '--out', out, '--edit', '--addr', '127.0.0.1:0'], { stdio: ['ignore', 'pipe', 'pipe'] });
  let log = '';
  editor.stderr.on('data', (b) => { log += b; });
  const url = await new Promise((resolve, reject) => {
    editor.stdout.on('data', (b) => {
      log += b;
      const m = String(b).match(/http:\/\/127\.0\.0\.1:\d+\//);
      if (m) resolve(m[0]);
    });
    editor.on('exit', (code) => reject(new Error(`salam init --edit exited ${code}: ${log}`)));
  });
  const before = JSON.parse(readFileSync(out, 'utf8')).points;
  const userDataDir = mkdtempSync(join(tmpdir(), 'salam-chromium-'));
  scratch.push(userDataDir);
  browser = await playwright.chromium.launchPersistentContext(userDataDir, {
    executablePath: CHROMIUM,
    headless: true,
    viewport: { width: 900, height: 700 },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--no-first-run', '--disable-background-networking'],
  });
  const page = await browser.newPage();
  const errors = [];
  page.on('pageerror', (e) => errors.push(e.message));
  await page.goto(url);
  await page.waitForSelector('body[data-ready="1"]', { timeout: 10000 });
  assert.equal(await page.locator('circle').count(), 29);
  assert.match(await page.locator('svg text').nth(21).textContent(), /^22 nose_tip/);
  const dot = page.locator('circle[data-id="22"]');
  const box = await dot.boundingBox();
  const [cx, cy] = [box.x + box.width / 2, box.y + box.height / 2];
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  for (let k = 1; k <= 5; k++) await page.mouse.move(cx + 4 * k, cy + 3 * k);
  await page.mouse.up();
  await page.click('#save');
  await page.waitForSelector('#status[data-state="saved"]', { timeout: 5000 });
  mkdirSync(OUT, { recursive: true });
  await page.screenshot({ path: join(OUT, 'init-edit.png') });
  assert.deepEqual(errors, []);
  let after = null;
  for (let k = 0; k < 20 && !after; k++) {
    const p = JSON.parse(readFileSync(out, 'utf8')).points;
    if (p['22'][0] !== before['22'][0]) after = p;
    else await sleep(100);
  }
  assert.ok(after, 'face.json was not rewritten');
  // The dot is drawn at the pixel's centre (x + 0.5): the drag moved it 20, 15 CSS px.
  assert.ok(Math.abs(after['22'][0] - before['22'][0] - 20) < 1.01, `x ${before['22']} -> ${after['22']}`);
  assert.ok(Math.abs(after['22'][1] - before['22'][1] - 15) < 1.01, `y ${before['22']} -> ${after['22']}`);
  for (const id of Object.keys(before)) {
    if (id === '22') continue;
    assert.ok(Math.abs(after[id][0] - before[id][0]) < 1e-3 && Math.abs(after[id][1] - before[id][1]) < 1e-3, `point ${id} moved`);
  }
  // The saved file is a valid init file: tracking starts from it.
  assert.equal(JSON.parse(readFileSync(out, 'utf8')).schema, 'fcp29');
});
