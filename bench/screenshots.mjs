// Chromium screenshots of texture mode for docs/img/: the page's render of
// a frame (drawn by the page itself, window.salam.drawFrame) beside the
// real frame, for moments picked from each clip's reference landmarks:
// mid-word (st_aoc, the mouth half open), a smile with teeth (lp_d19, the
// widest mouth), a blink (st_aoc, the eyes most closed) and a head turn
// (st_katie, the nose furthest from the eyes' middle).
// usage: node bench/screenshots.mjs [DATA_DIR]   (SALAM_BIN: the binary; run from the repository root)
import { spawn } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { salam, salamBin, ROOT } from '../web/test/salam.js';
import { why, waitFor, launch } from '../web/test/chromium.js';

if (why) throw new Error(why);
const data = process.argv[2] || join(ROOT, '../shared/data/real');
const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]);
const mean = (pts) => [pts.reduce((s, p) => s + p[0], 0) / pts.length, pts.reduce((s, p) => s + p[1], 0) / pts.length];
// iBUG-68 measures, in units of the eye-corner distance.
const iod = (f) => dist(f[36], f[45]);
const open = (f) => dist(f[62], f[66]) / iod(f);
const wide = (f) => dist(f[48], f[54]) / iod(f);
const eyes = (f) => (dist(f[37], f[41]) + dist(f[38], f[40]) + dist(f[43], f[47]) + dist(f[44], f[46])) / iod(f);
const turn = (f) => Math.abs(f[30][0] - mean([f[36], f[45]])[0]) / iod(f);
const pick = (frames, score) => frames.reduce((best, f, k) => (f && k > 0 && score(f) > score(frames[best] ?? f) ? k : best), 1);
const shots = [
  ['mid-word', 'st_aoc', (f) => -Math.abs(open(f) - 0.25)],
  ['smile-teeth', 'lp_d19', wide],
  ['blink', 'st_aoc', (f) => -eyes(f)],
  ['head-turn', 'st_katie', turn],
];

const tmp = mkdtempSync(join(tmpdir(), 'salam-shots-'));
const relay = spawn(salamBin(), ['serve', '--addr', '127.0.0.1:0'], { stdio: ['ignore', 'pipe', 'pipe'] });
let log = '';
relay.stdout.on('data', (d) => { log += d; });
const ctx = await launch(join(tmp, 'profile'), { viewport: { width: 1100, height: 900 } });
try {
  const port = Number((await waitFor(() => log.match(/listening on http:\/\/127\.0\.0\.1:(\d+)/), 20000, 'the relay'))[1]);
  for (const [name, clip, score] of shots) {
    const seq = join(data, clip);
    const ref = JSON.parse(readFileSync(join(seq, 'landmarks_ref.json'), 'utf8')).frames;
    const frame = pick(ref, score);
    const file = join(tmp, `${clip}.salam`);
    salam('encode', seq, '--live', '--keyframe', '--out', file);
    const page = await ctx.newPage();
    await page.goto(`http://127.0.0.1:${port}/room/${name}`);
    await waitFor(() => page.evaluate(() => window.salam?.connected()), 10000, 'the page');
    salam('send', file, '--server', `ws://127.0.0.1:${port}`, '--room', name);
    await waitFor(() => page.evaluate(() => window.salam.perf()[0]?.drawnTextured), 20000, 'the texture');
    const [s] = await page.evaluate(() => window.salam.streams());
    const real = readFileSync(join(seq, 'frames', `${String(frame + 1).padStart(6, '0')}.jpg`)).toString('base64');
    const jpeg = await page.evaluate(async ([id, f, b64]) => {
      const img = window.salam.drawFrame(id, f, true);
      const bytes = Uint8Array.from(atob(b64), (ch) => ch.charCodeAt(0));
      const photo = await createImageBitmap(new Blob([bytes], { type: 'image/jpeg' }));
      const w = photo.width, h = photo.height;
      const out = new OffscreenCanvas(2 * w, h);
      const c = out.getContext('2d');
      c.drawImage(photo, 0, 0);
      const r = new OffscreenCanvas(img.width, img.height);
      r.getContext('2d').putImageData(img, 0, 0);
      c.drawImage(r, w, 0, w, h);
      const blob = await out.convertToBlob({ type: 'image/jpeg', quality: 0.85 });
      const buf = new Uint8Array(await blob.arrayBuffer());
      let bin = '';
      for (const b of buf) bin += String.fromCharCode(b);
      return btoa(bin);
    }, [s.id, frame, real]);
    const out = join(ROOT, 'docs/img', `texture-${name}.jpg`);
    writeFileSync(out, Buffer.from(jpeg, 'base64'));
    console.log(`${out}: ${clip} frame ${frame + 1} (real left, page right)`);
    await page.close();
  }
} finally {
  await ctx.close();
  relay.kill('SIGTERM');
  rmSync(tmp, { recursive: true, force: true });
}
