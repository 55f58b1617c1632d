// The viewer in real Chromium (Debian's, driven by playwright-core): a relay,
// `salam send --realtime` of a real clip, and pages that must decode every
// frame to what `salam decode` writes; a late joiner; a relay restart; a
// page of a foreign origin. Screenshots go to $SALAM_WEB_OUT (default
// target/web-test).
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn, execFileSync } from 'node:child_process';
import { existsSync, mkdirSync, readFileSync, writeFileSync, mkdtempSync, rmSync } from 'node:fs';
import { createServer } from 'node:http';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { readContainer } from '../envelope.js';
import { Reader } from '../postcard.js';
import { salam, salamBin, ROOT, tmp } from './salam.js';
import { why, OUT, sleep, waitFor, launch } from './chromium.js';

const OPTS = why ? { skip: why } : {};

if (why) {
  if (process.env.CI) test('browser test prerequisites', () => assert.fail(why));
  else test(`browser tests (skipped: ${why})`, { skip: why }, () => {});
}

const children = new Set();
function run(args, onLine, env = {}) {
  const p = spawn(salamBin(), args, { stdio: ['ignore', 'pipe', 'pipe'], env: { ...process.env, SALAM_LOG: 'debug', ...env } });
  children.add(p);
  let err = '';
  p.output = () => err;
  p.stderr.on('data', (d) => { err += d; });
  p.stdout.on('data', (d) => { err += d; onLine?.(String(d)); });
  p.done = new Promise((res) => p.on('exit', (code) => { children.delete(p); res({ code, err }); }));
  return p;
}

/** Starts `salam serve` on `port` (0 = any); resolves with {proc, port}. */
function serve(port = 0, extra = [], env = {}) {
  return new Promise((resolve, reject) => {
    const p = run(['serve', '--addr', `127.0.0.1:${port}`, ...extra], (s) => {
      const m = s.match(/listening on http:\/\/127\.0\.0\.1:(\d+)/);
      if (m) resolve({ proc: p, port: Number(m[1]) });
    }, env);
    p.done.then(({ code, err }) => reject(new Error(`salam serve exited ${code}: ${err}`)));
  });
}

async function stop(p) {
  if (!p || p.exitCode !== null) return;
  p.kill('SIGTERM');
  await p.done;
}

let browser = null;
let clip = null;
let want = null;
let intra = [];
let relay = null;
let userDataDir = null;
const scratch = [];

before(async () => {
  if (why) return;
  mkdirSync(OUT, { recursive: true });
  const real = join(ROOT, '../shared/data/real/lp_d13');
  const src = existsSync(real) ? real : join(ROOT, 'data/sample/speech_salam');
  if (!existsSync(real) && process.env.CI) throw new Error('../shared/data/real/lp_d13 is missing');
  const d = tmp();
  scratch.push(d);
  clip = join(d, 'clip.salam');
  salam('encode', src, '--out', clip, '--keyframe');
  salam('decode', clip, '--out', join(d, 'decoded.json'));
  want = JSON.parse(readFileSync(join(d, 'decoded.json'), 'utf8')).frames;
  // Frame numbers of the I-frames (format 2: an I packet names its first frame).
  intra = readContainer(new Uint8Array(readFileSync(clip)))
    .filter((p) => p.type === 'frame' && p.intra)
    .map((p) => (p.format === 2 ? p.start.index : p.seq));
  userDataDir = mkdtempSync(join(tmpdir(), 'salam-chromium-'));
  scratch.push(userDataDir);
  browser = await launch(userDataDir);
  relay = await serve();
});

after(async () => {
  await browser?.close();
  for (const p of children) await stop(p);
  for (const d of scratch) rmSync(d, { recursive: true, force: true });
});

function send(port, room, extra = []) {
  return run(['send', clip, '--server', `ws://127.0.0.1:${port}`, '--room', room, '--realtime', ...extra]);
}

async function open(port, room) {
  const page = await browser.newPage();
  const logs = [];
  page.on('console', (m) => logs.push(m.text()));
  page.on('pageerror', (e) => logs.push(`pageerror: ${e.message}`));
  await page.goto(`http://127.0.0.1:${port}/room/${room}`);
  await waitFor(() => page.evaluate(() => window.salam?.connected()), 10000, 'the page to connect');
  page.logs = logs;
  return page;
}

/** Checks every decoded frame the page still holds against `salam decode`. */
async function compare(page, id, from, to) {
  const got = await page.evaluate(([i, a, b]) => {
    const out = [];
    for (let f = a; f < b; f++) out.push(window.salam.fcps(i, f));
    return out;
  }, [id, from, to]);
  let worst = 0;
  got.forEach((g, k) => {
    assert.ok(g, `frame ${from + k} not decoded`);
    for (let j = 1; j <= 29; j++) {
      const w = want[from + k][String(j)];
      worst = Math.max(worst, Math.abs(g[String(j)][0] - w[0]), Math.abs(g[String(j)][1] - w[1]));
    }
  });
  assert.ok(worst <= 1e-3, `FCPs differ from salam decode by ${worst} px`);
  return worst;
}

test('the page decodes every frame of a live call like salam decode', OPTS, async () => {
  const page = await open(relay.port, 'call');
  const sender = send(relay.port, 'call');
  const n = want.length;
  await waitFor(async () => (await page.evaluate(() => window.salam.streams()[0]?.frames ?? 0)) > 0, 10000, 'a first frame');
  // A screenshot mid-expression (frame ~60 % through the clip).
  await waitFor(async () => (await page.evaluate(() => window.salam.streams()[0]?.frames ?? 0)) >= Math.floor(n * 0.6), 60000, 'frames');
  await page.screenshot({ path: join(OUT, 'viewer-texture.png') });
  await page.click('#cartoon');
  await sleep(300);
  await page.screenshot({ path: join(OUT, 'viewer-cartoon.png') });
  await page.click('#cartoon');
  const { code } = await sender.done;
  assert.equal(code, 0, 'salam send');
  const [s] = await waitFor(async () => {
    const st = await page.evaluate(() => window.salam.streams());
    return st.length && st[0].frames >= n ? st : null;
  }, 10000, 'all frames');
  assert.equal(s.frames, n, 'frames decoded');
  assert.equal(s.resyncs, 0);
  await compare(page, s.id, 0, n);
  const perf = await page.evaluate(() => window.salam.perf());
  // The page's own benchmark (numbers for the README, not a pass/fail bar).
  const bench = await page.evaluate((id) => [window.salam.bench(id, 300, true), window.salam.bench(id, 300, false)], s.id);
  // Page weight: the document and every file it loaded (the keyframe comes in the stream).
  const weight = await page.evaluate(() => performance.getEntriesByType('navigation').concat(performance.getEntriesByType('resource'))
    .reduce((a, e) => a + e.encodedBodySize, 0));
  const overlay = await page.textContent('.tile .stats');
  writeFileSync(join(OUT, 'perf.json'), JSON.stringify({ bench, perf, weight, overlay, streams: [s], logs: page.logs }, null, 1));
  // On the wire, gzipped by the relay: 46.6 kB on 2026-12-25 (129 kB plain,
  // with the voice's playout, the palette and the patch bank).
  assert.ok(weight > 10000 && weight <= 60 * 1024, `page weight ${weight} B`);
  assert.ok(perf[0].renders > 10 && perf[0].webgl, JSON.stringify(perf));
  await page.setViewportSize({ width: 360, height: 640 });
  await sleep(200);
  await page.screenshot({ path: join(OUT, 'viewer-360px.png') });
  assert.ok(!page.logs.some((l) => l.startsWith('pageerror')), page.logs.join('\n'));
  await page.close();
});

test('a late joiner starts at an I-frame', OPTS, async () => {
  const sender = send(relay.port, 'late');
  await sleep(2500);
  const page = await open(relay.port, 'late');
  const s = await waitFor(async () => (await page.evaluate(() => window.salam.streams()))[0]?.firstFrame ?? null, 10000, 'a decoded frame');
  const [st] = await page.evaluate(() => window.salam.streams());
  assert.ok(st.firstFrame > 0, 'joined late');
  assert.ok(intra.includes(st.firstFrame), `first frame ${st.firstFrame} is not an I-frame (${intra})`);
  void s;
  await sender.done;
  const [fin] = await waitFor(async () => {
    const x = await page.evaluate(() => window.salam.streams());
    return x[0]?.ended ? x : null;
  }, 10000, 'the stream end');
  await compare(page, fin.id, fin.firstFrame, want.length);
  await page.close();
});

test('the page recovers after the relay restarts', OPTS, async () => {
  const r = await serve();
  const page = await open(r.port, 'restart');
  const sender = send(r.port, 'restart');
  const total = async () => (await page.evaluate(() => window.salam.streams())).reduce((a, s) => a + s.frames, 0);
  await waitFor(async () => (await total()) > 30, 20000, 'frames before the restart');
  await stop(r.proc);
  // The page's recovery is under test, not the sender's (relay_e2e covers
  // that): a fresh sender after the restart, so the clip cannot run out
  // while the old one backs off (up to 5 s) and waits for an I-frame.
  await stop(sender);
  await waitFor(async () => !(await page.evaluate(() => window.salam.connected())), 5000, 'the page to notice');
  assert.match(await page.textContent('#message'), /reconnecting/);
  await page.screenshot({ path: join(OUT, 'viewer-relay-down.png') });
  const before = await total();
  const r2 = await serve(r.port);
  await waitFor(async () => page.evaluate(() => window.salam.connected()), 15000, 'the page to reconnect');
  const sender2 = send(r2.port, 'restart');
  await waitFor(async () => (await total()) > before + 25, 20000, 'frames after the restart');
  await stop(sender2);
  // The frames decoded since the restart (the newest stream) are the clip's own.
  const s = (await page.evaluate(() => window.salam.streams())).at(-1);
  const have = await page.evaluate((id) => {
    const out = [];
    for (let f = 0; f < 100000; f++) if (window.salam.fcps(id, f)) out.push(f);
    return out;
  }, s.id);
  const recent = have.filter((f) => f < want.length).slice(-20);
  assert.ok(recent.length === 20 && recent[19] - recent[0] === 19, `contiguous frames after the restart: ${recent}`);
  await compare(page, s.id, recent[0], recent[19] + 1);
  await page.close();
  await stop(r2.proc);
});

test('a page from another origin is refused', OPTS, async () => {
  const html = (port) => `<!doctype html><script>
    const ws = new WebSocket('ws://127.0.0.1:${port}/ws/call?role=view');
    window.result = new Promise((r) => { ws.onopen = () => r('open'); ws.onerror = () => r('refused'); });
  </script>`;
  const foreign = createServer((req, res) => {
    res.writeHead(200, { 'content-type': 'text/html' });
    res.end(html(Number(new URL(req.url, 'http://x').searchParams.get('relay'))));
  });
  await new Promise((r) => foreign.listen(0, '127.0.0.1', r));
  const fport = foreign.address().port;
  const page = await browser.newPage();
  await page.goto(`http://127.0.0.1:${fport}/?relay=${relay.port}`);
  assert.equal(await page.evaluate(() => window.result), 'refused');
  // The same page, allowed by --allow-origin, may connect.
  const r = await serve(0, ['--allow-origin', `http://127.0.0.1:${fport}`]);
  await page.goto(`http://127.0.0.1:${fport}/?relay=${r.port}`);
  assert.equal(await page.evaluate(() => window.result), 'open');
  await page.close();
  foreign.close();
  await stop(r.proc);
});

test('pages are served with CSP, types and validators', OPTS, async () => {
  const base = `http://127.0.0.1:${relay.port}`;
  const room = await fetch(`${base}/room/call`);
  assert.equal(room.status, 200);
  assert.match(room.headers.get('content-type'), /^text\/html/);
  assert.match(room.headers.get('content-security-policy'), /script-src 'self'/);
  assert.equal(room.headers.get('cache-control'), 'no-cache');
  const js = await fetch(`${base}/web/codec.js`);
  assert.match(js.headers.get('content-type'), /^text\/javascript/);
  const again = await fetch(`${base}/web/codec.js`, { headers: { 'if-none-match': js.headers.get('etag') } });
  assert.equal(again.status, 304);
  assert.equal((await fetch(`${base}/room/bad%2Fname`)).status, 400);
  assert.equal((await fetch(`${base}/web/package.json`)).status, 404);
  const page = await browser.newPage();
  await page.goto(`${base}/`);
  await page.fill('#room', 'call');
  await page.fill('#token', 'secret-token');
  await page.click('button[type=submit]');
  await page.waitForURL(/\/room\/call/);
  assert.ok(!page.url().includes('?'), 'no query string');
  await waitFor(() => page.evaluate(() => window.salam?.connected()), 10000, 'connect');
  assert.ok(!page.url().includes('secret-token'), 'the token left the address bar');
  await page.close();
});

test('a token travels only as a subprotocol: it works, and no URL or log holds it', OPTS, async () => {
  const env = { SALAM_SECRET: 'browser-test-secret' };
  const r = await serve(0, [], env);
  const token = execFileSync(salamBin(), ['token', '--room', 'tok', '--role', 'view', '--ttl', '10m'], { env: { ...process.env, ...env }, encoding: 'utf8' }).trim();
  const page = await browser.newPage();
  const urls = [];
  page.on('request', (q) => urls.push(q.url()));
  page.on('websocket', (w) => urls.push(w.url()));
  await page.goto(`http://127.0.0.1:${r.port}/room/tok#token=${token}`);
  await waitFor(() => page.evaluate(() => window.salam?.connected()), 10000, 'a connection with the token');
  assert.ok(!page.url().includes(token), 'the token left the address bar');
  assert.ok(urls.length > 3 && urls.every((u) => !u.includes(token)), urls.join('\n'));
  const bare = await browser.newPage();
  await bare.goto(`http://127.0.0.1:${r.port}/room/tok`);
  await sleep(1500);
  assert.equal(await bare.evaluate(() => window.salam.connected()), false, 'no token, no connection');
  await page.close();
  await bare.close();
  await stop(r.proc);
  assert.ok(!r.proc.output().includes(token.split('.')[2]), 'the relay log holds the token');
});

test('the page plays envelope format 2 (the wire branch\'s vectors, relay messages routed in)', OPTS, async () => {
  // The relay on this branch speaks format 1; until the wire branch lands,
  // Playwright plays the relay's part: the welcome, then each packet with its stream id.
  const dir = join(ROOT, 'proto/vectors');
  const page = await browser.newPage();
  for (const name of ['still_skip_keepalive', 'short_lost_keyframe']) {
    const bytes = new Uint8Array(readFileSync(join(dir, `${name}.salam`)));
    const want2 = JSON.parse(readFileSync(join(dir, `${name}.json`), 'utf8')).frames;
    const r = new Reader(bytes, 6);
    const packets = [];
    while (r.pos < bytes.length) {
      const n = r.u32();
      packets.push(bytes.subarray(r.pos, r.pos + n));
      r.pos += n;
    }
    if (name === 'still_skip_keepalive') {
      // A real texture, the way format 2 sends it: a rectangle, the JPEG, in pieces of ≤ 1 kB.
      const jpeg = readFileSync(join(ROOT, 'data/sample/speech_salam/frames/000001.jpg'));
      const blob = Buffer.concat([Buffer.from([0, 0, 0x80, 0x05, 0xea, 0x03]), jpeg]); // 0, 0, 640, 490
      const pieces = [];
      for (let off = 0; off < blob.length; off += 1024) {
        const varint = (v) => { const b = []; do { b.push((v & 0x7f) | (v > 0x7f ? 0x80 : 0)); v >>>= 7; } while (v); return b; };
        pieces.push(Buffer.concat([Buffer.from([0x11, ...varint(blob.length), ...varint(off)]), blob.subarray(off, off + 1024)]));
      }
      packets.splice(2, 0, ...pieces);
    }
    await page.routeWebSocket(/\/ws\//, (ws) => {
      ws.send(JSON.stringify({ type: 'welcome', id: 1, room: 'v2', role: 'view', streams: [], participants: [], viewers: 1 }));
      ws.send(JSON.stringify({ type: 'stream_started', id: 7, name: name, fps: 25, width: 640, height: 490 }));
      for (const p of packets) ws.send(Buffer.concat([Buffer.from([0, 0, 0, 7]), Buffer.from(p)]));
    });
    await page.goto(`http://127.0.0.1:${relay.port}/room/v2`);
    const [s] = await waitFor(async () => {
      const x = await page.evaluate(() => window.salam.streams());
      return x[0]?.ended ? x : null;
    }, 10000, 'the format-2 stream to end');
    assert.equal(s.frames, want2.length, `${name}: one frame per frame number, held ones included`);
    if (name === 'still_skip_keepalive') {
      await waitFor(async () => (await page.evaluate(() => window.salam.perf()))[0]?.textured, 5000, 'the texture');
      await page.screenshot({ path: join(OUT, 'viewer-format2-texture.png') });
    }
    const got = await page.evaluate((n) => Array.from({ length: n }, (_, f) => window.salam.fcps(7, f)), want2.length);
    got.forEach((g, f) => {
      for (let j = 1; j <= 29; j++) {
        for (let c = 0; c < 2; c++) assert.ok(Math.abs(g[String(j)][c] - want2[f].fcps[j - 1][c]) <= 1e-3, `${name} frame ${f}`);
      }
    });
    await page.unrouteAll();
  }
  await page.close();
});
