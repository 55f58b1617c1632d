// The viewer page (/room/{room}): one websocket to the relay as a viewer,
// one decoder and one tile per stream, drawing at the display's rate, and
// the voice of each played in step with its face (playout.js) once a click
// unmutes the page. `#me=NAME` (what `salam call` prints) hides the
// caller's own stream: no mirror, no echo.
// The token comes from the fragment (#token=…) and travels only as a
// websocket subprotocol: never in a URL, never logged.

import { parseRelayMessage, parseKeyframeImage, KeyframeAssembler } from './envelope.js';
import { Decoder, CodecError } from './codec.js';
import { Tile } from './tile.js';
import { VoiceTrack } from './voice.js';
import { AudioOut, StreamPlayout } from './playout.js';

const room = decodeURIComponent(location.pathname.split('/').pop() || '');
const frag = new URLSearchParams(location.hash.slice(1));
const token = frag.get('token') || '';
const me = frag.get('me') || '';
const myName = frag.get('name') || me;
if (token) history.replaceState(null, '', location.pathname); // out of the address bar and history

const $ = (id) => document.getElementById(id);
$('room-name').textContent = room;
document.title = `Salam — ${room}`;

/** Frames kept per stream for `window.salam.fcps` (the issue asks ≥ 1,000). */
const KEEP_FRAMES = 2000;
const KEYFRAME_REQUEST_MS = 250;
/** Bytes a websocket message costs on the wire besides its packet (frame
 * header, TCP, IP, Ethernet): the figure `salam encode` reports wire rates with. */
const WIRE_OVERHEAD_BYTES = 60;

const streams = new Map();
const audioOut = new AudioOut();

// Browsers play sound only after a gesture: the first click (or key) unmutes.
function unmute() {
  audioOut.resume();
}
for (const ev of ['pointerdown', 'keydown']) document.addEventListener(ev, unmute);
let ws = null;
let attempts = 0;
let everOpen = false;

function setConn(state, text) {
  const el = $('conn');
  el.dataset.state = state;
  el.textContent = text;
}

/** While the relay is up, the badge says whether anyone is sending. */
function showCallState() {
  if (!ws || ws.readyState !== 1) return;
  const all = [...streams.values()].filter((s) => s.tile);
  if (all.some((s) => !s.ended)) setConn('open', 'connected');
  else if (all.length) setConn('ended', 'stream ended');
  else setConn('idle', 'waiting for a stream');
}

// The mode control shows what is drawn (no photo yet: the cartoon).
let wantCartoon = $('cartoon').checked;
$('cartoon').addEventListener('change', () => { wantCartoon = $('cartoon').checked; });

function showMode() {
  const tiles = [...streams.values()].filter((s) => s.tile?.model);
  const box = $('cartoon');
  const canTexture = tiles.some((s) => s.tile.renderer?.canTexture);
  box.disabled = tiles.length > 0 && !canTexture;
  box.checked = tiles.length ? !tiles.some((s) => s.tile.drawnTextured) : wantCartoon;
  box.parentElement.title = box.disabled ? 'no photo yet: the cartoon is drawn' : '';
}

function message(text) {
  const el = $('message');
  el.hidden = !text;
  el.textContent = text || '';
}

function stream(id, name) {
  let s = streams.get(id);
  if (!s) {
    s = {
      id, name: name || `stream ${id}`, decoder: null, header: null, frames: 0, resyncs: 0,
      fcps: new Map(), bytes: [], faceLost: false, ended: false, waitingIntra: true, lastKeyReq: 0,
      latency: [], decodeMs: 0, decoded: 0, tile: null, voice: null, audioPackets: 0,
      playout: new StreamPlayout(audioOut),
    };
    streams.set(id, s);
  }
  if (name) s.name = name;
  return s;
}

/** How long an ended stream's tile stays, with its message, before it goes. */
const ENDED_TILE_MS = 20000;

function ended(s) {
  s.ended = true;
  s.tile?.setState('stream ended');
  showCallState();
  clearTimeout(s.removal);
  s.removal = setTimeout(() => {
    if (!s.ended) return;
    s.tile?.el.remove();
    streams.delete(s.id);
    if (![...streams.values()].some((x) => x.tile)) $('empty').hidden = false;
    showCallState();
  }, ENDED_TILE_MS);
}

function requestKeyframe(s) {
  const now = performance.now();
  if (ws && ws.readyState === 1 && now - s.lastKeyReq > KEYFRAME_REQUEST_MS) {
    s.lastKeyReq = now;
    ws.send(JSON.stringify({ type: 'keyframe_request', stream: s.id }));
  }
}

function onHeader(s, h) {
  try {
    s.decoder = new Decoder(h);
  } catch (e) {
    s.decoder = null;
    s.error = `cannot decode this stream: ${e.message}`;
    return;
  }
  s.header = h;
  s.playout.reset();
  s.voice?.close();
  s.voice = null;
  if (h.audio && typeof AudioDecoder !== 'undefined') {
    try {
      s.voice = new VoiceTrack(h.audio);
      const frameMs = h.audio.frameUs / 1000;
      s.voice.onFrame = (index, samples, sampleRate) => s.playout.play(h.epochUs / 1000 + index * frameMs, samples, sampleRate);
    } catch {
      s.voice = null; // no Opus here: the face alone
    }
  }
  s.keyframe = new KeyframeAssembler();
  s.ended = false;
  s.error = '';
  s.waitingIntra = true;
  if (!s.tile) {
    s.tile = new Tile(s);
    $('tiles').append(s.tile.el);
  }
  s.tile.setStream(h, s.decoder.header);
  $('empty').hidden = true;
  showCallState();
}

function onFrame(s, p) {
  const wall = Date.now();
  if (!s.decoder) return;
  if (s.waitingIntra && !p.intra) {
    requestKeyframe(s);
    return;
  }
  const t0 = performance.now();
  let out;
  try {
    out = s.decoder.decode(p);
  } catch (e) {
    if (!(e instanceof CodecError)) throw e;
    if (!s.waitingIntra) s.resyncs++;
    s.waitingIntra = true;
    requestKeyframe(s);
    return;
  }
  s.decodeMs += performance.now() - t0;
  s.decoded += out.length;
  s.waitingIntra = false;
  record(s, out, p);
  s.latency.push([performance.now(), wall - frameTimeMs(s, p, out[out.length - 1].index, out.length - 1)]);
}

// Capture time of a frame: format 1 dates each packet, format 2 the stream (epoch + index/fps).
function frameTimeMs(s, p, index, k) {
  const fps = s.header.fps > 0 ? s.header.fps : 25;
  if (s.header.format === 2) return s.header.epochUs / 1000 + Math.round((index * 1e6) / fps) / 1000;
  return p.timestampUs / 1000 + (k * 1000) / fps;
}

function record(s, out, p) {
  if (!out.length) return;
  const first = p ? out.length - p.count : 0; // format 2: held frames come before the packet's own
  out.forEach((f, k) => {
    s.fcps.set(f.index, f.fcps);
    s.lastIndex = f.index;
    if (s.fcps.size > KEEP_FRAMES) s.fcps.delete(s.fcps.keys().next().value);
    s.frames++;
    s.tile.push(f, frameTimeMs(s, p, f.index, k - first), !!p && k >= first);
  });
  s.faceLost = out[out.length - 1].faceLost;
}

// Format 2: a keep-alive or the end says the face held still up to a frame.
function onHold(s, seq, next) {
  if (!s.decoder || s.waitingIntra) return;
  try {
    record(s, s.decoder.holdUntil(seq, next), null);
  } catch (e) {
    if (!(e instanceof CodecError)) throw e;
    s.resyncs++;
    s.waitingIntra = true;
    requestKeyframe(s);
  }
}

function onBinary(buf) {
  let msg;
  try {
    msg = parseRelayMessage(new Uint8Array(buf));
  } catch {
    return; // not a packet we understand: skip it, keep the call going
  }
  const s = stream(msg.id);
  if (me && s.name === me) return; // the caller's own stream
  // [time, envelope bytes, of which FAP payload, of which keyframe (photo) data]
  const sum = (type, len) => msg.packets.reduce((n, p) => n + (p.type === type ? len(p) : 0), 0);
  s.bytes.push([performance.now(), buf.byteLength - 4,
    sum('frame', (p) => p.payload.length), sum('keyframe', (p) => p.data.length)]);
  for (const p of msg.packets) onPacket(s, p);
}

function onPacket(s, p) {
  if (p.type === 'audio') {
    s.audioPackets++;
    s.voice?.add(p);
    return;
  }
  if (p.type === 'patch') {
    // Drawn from the frame after the last decoded (or its own, if later): as salam render replays a stream.
    s.tile?.addPatch(p, Math.max(p.frame, (s.lastIndex ?? -1) + 1));
    return;
  }
  if (p.type === 'header') onHeader(s, p);
  else if (p.type === 'frame') onFrame(s, p);
  else if (p.type === 'keepalive') onHold(s, p.seq, p.next);
  else if (p.type === 'keyframe') {
    s.keyframeTotal = (s.keyframeTotal ?? 0) + p.data.length;
    const blob = s.keyframe?.add(p);
    if (blob) {
      try {
        const { rect, jpeg } = parseKeyframeImage(blob);
        s.keyframeBytes = blob.length;
        s.tile?.setKeyframe(jpeg, rect);
      } catch {
        s.tile?.setState('bad keyframe: cartoon only');
      }
    }
  } else {
    if (p.format === 2) onHold(s, p.seq, p.frames);
    ended(s);
  }
}

function onText(text) {
  let m;
  try {
    m = JSON.parse(text);
  } catch {
    return;
  }
  switch (m.type) {
    case 'welcome': {
      const live = new Set((m.streams || []).map((st) => st.id));
      for (const s of streams.values()) {
        if (!live.has(s.id)) ended(s);
      }
      for (const st of m.streams || []) stream(st.id, st.name);
      break;
    }
    case 'stream_started':
      stream(m.id, m.name).tile?.setState('');
      break;
    case 'stream_ended': {
      const s = streams.get(m.stream);
      if (s) ended(s);
      break;
    }
    case 'face_lost': {
      const s = streams.get(m.stream);
      if (s) s.faceLost = !!m.lost;
      break;
    }
    case 'error':
      message(`relay: ${m.message}`);
      break;
    default:
  }
}

function connect() {
  const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
  const q = new URLSearchParams({ role: 'view' });
  if (myName) q.set('name', myName);
  const protocols = token ? ['salam', `token.${token}`] : ['salam'];
  setConn(everOpen ? 'reconnecting' : 'connecting', everOpen ? 'reconnecting…' : 'connecting…');
  ws = new WebSocket(`${proto}//${location.host}/ws/${encodeURIComponent(room)}?${q}`, protocols);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => {
    attempts = 0;
    everOpen = true;
    setConn('open', 'connected');
    showCallState();
    message('');
    // After a reconnect the relay replays each stream from its last I-frame;
    // the decoders must resync there, not continue from before.
    for (const s of streams.values()) s.waitingIntra = true;
  };
  ws.onmessage = (e) => (typeof e.data === 'string' ? onText(e.data) : onBinary(e.data));
  ws.onclose = (e) => {
    ws = null;
    const delay = Math.min(8000, 500 * 2 ** attempts) * (0.8 + 0.4 * Math.random());
    attempts++;
    for (const s of streams.values()) s.tile?.setState('relay connection lost');
    const why = e.reason ? ` (${e.reason})` : '';
    message(everOpen
      ? `Lost the relay${why}; reconnecting in ${(delay / 1000).toFixed(1)} s. If the relay restarted, the picture comes back at the next I-frame.`
      : `Cannot reach the relay${why}; retrying in ${(delay / 1000).toFixed(1)} s.`);
    setConn('reconnecting', 'disconnected');
    setTimeout(connect, delay);
  };
}

function rate(list, now, windowMs) {
  while (list.length && list[0][0] < now - windowMs) list.shift();
  return list;
}

function frame() {
  const now = performance.now();
  $('unmute').hidden = !audioOut.ctx || audioOut.running() || ![...streams.values()].some((s) => s.voice);
  const showStats = $('stats-on').checked;
  const cartoon = wantCartoon;
  for (const s of streams.values()) {
    if (!s.tile) continue;
    const b = rate(s.bytes, now, 2000);
    const kbps = (i) => (b.reduce((a, x) => a + x[i], 0) * 8) / 2000;
    s.kbps = kbps(1);
    s.payloadKbps = kbps(2);
    s.keyframeKbps = kbps(3);
    s.wireKbps = s.kbps + (b.length * WIRE_OVERHEAD_BYTES * 8) / 2000;
    const lat = rate(s.latency, now, 2000);
    s.latencyMs = lat.length ? lat.reduce((a, x) => a + x[1], 0) / lat.length : NaN;
    s.packetsPerSec = b.length / 2;
    s.tile.draw(now, cartoon);
    // The sender lost the face: the picture holds, dimmed, until it is back.
    s.tile.el.classList.toggle('lost', !!s.faceLost);
    if (showStats) s.tile.showStats(statsText(s));
    else s.tile.showStats('');
  }
  showMode();
  requestAnimationFrame(frame);
}

function statsText(s) {
  const t = s.tile.perf();
  return [
    // What the stream costs, apart: the FAPs, the photo (sent once), and
    // everything on the wire (packets + per-message headers).
    `payload ${s.payloadKbps.toFixed(2)} kbit/s  photo ${s.keyframeKbps.toFixed(2)} kbit/s`
      + (s.keyframeBytes ? ` (${(s.keyframeBytes / 1024).toFixed(1)} kB once)` : ''),
    `wire ${s.wireKbps.toFixed(2)} kbit/s  ${s.packetsPerSec.toFixed(1)} pkt/s`,
    `latency ${Number.isFinite(s.latencyMs) ? s.latencyMs.toFixed(1) : '–'} ms  resyncs ${s.resyncs}`,
    `frames ${s.frames}  face ${s.faceLost ? 'LOST' : 'ok'}`,
    ...voiceStats(s),
    `decode ${(s.decoded ? s.decodeMs / s.decoded : 0).toFixed(3)} ms/frame  render ${t.renderMs.toFixed(2)} ms`,
  ].join('\n');
}

// The voice's lines: its level, the jitter buffer (voice scheduled ahead,
// and how far behind capture it is heard) and the A/V offset.
function voiceStats(s) {
  if (!s.voice) return [];
  if (!audioOut.running()) return ['voice muted: click the page to hear it'];
  const p = s.playout;
  const level = Number.isFinite(p.levelDb) ? `${p.levelDb.toFixed(0)} dBFS` : 'silent';
  const av = Number.isFinite(p.avNow) ? `${p.avNow >= 0 ? '+' : ''}${p.avNow.toFixed(0)} ms` : '–';
  return [
    `voice ${level}  buffer ${p.bufferMs.toFixed(0)} ms  A/V ${av}`,
    `playout ${playoutLatency(s).toFixed(0)} ms behind capture  rebuffers ${p.rebuffers}`,
  ];
}

// Capture → heard (ms): stream times are the sender's wall clock, the delay maps them onto performance.now().
function playoutLatency(s) {
  return (s.playout.delay ?? NaN) + performance.timeOrigin;
}

/** Test and debug hooks (the contract): no secrets in them. */
window.salam = {
  streams: () => [...streams.values()].filter((s) => !(me && s.name === me)).map((s) => ({
    id: s.id, name: s.name, frames: s.frames, resyncs: s.resyncs, kbps: s.kbps ?? 0,
    payloadKbps: s.payloadKbps ?? 0, keyframeKbps: s.keyframeKbps ?? 0, wireKbps: s.wireKbps ?? 0,
    keyframeBytes: s.keyframeBytes ?? 0, keyframeTotal: s.keyframeTotal ?? 0,
    ended: s.ended, waitingIntra: s.waitingIntra, firstFrame: s.fcps.keys().next().value ?? null,
  })),
  fcps: (id, frame) => {
    const p = streams.get(id)?.fcps.get(frame);
    if (!p) return null;
    return Object.fromEntries(p.map((q, i) => [String(i + 1), [q[0], q[1]]]));
  },
  perf: () => [...streams.values()].filter((s) => s.tile).map((s) => ({
    id: s.id, decodeMsPerFrame: s.decoded ? s.decodeMs / s.decoded : 0, ...s.tile.perf(),
  })),
  connected: () => !!ws && ws.readyState === 1,
  /** Which bank slots stream `id`'s page draws over frame `frame` in texture mode ([] when none). */
  patchesAt: (id, frame) => {
    const s = streams.get(id);
    const p = s?.fcps.get(frame);
    if (!p || !s.tile?.bank) return null;
    return s.tile.bank.overlays(p).map((o) => o.entry.patch.slot);
  },
  /** Stream `id`'s bank: [{slot, region, frame, at}] (at: the first frame it is drawn at). */
  bank: (id) => streams.get(id)?.tile?.bank?.list() ?? null,
  /** Draws frame `frame` of stream `id` now; its ImageData (vs salam render). */
  drawFrame: (id, frame, textured) => {
    const s = streams.get(id);
    const p = s?.fcps.get(frame);
    if (!p || !s.tile?.model) return null;
    s.tile.renderer.draw(s.tile.model.pose(p), textured, s.tile.overlays(p, textured));
    s.tile.lastKey = null;
    const c = s.tile.canvas;
    // Same task as the draw: WebGL clears once shown.
    const copy = new OffscreenCanvas(c.width, c.height).getContext('2d');
    copy.drawImage(c, 0, 0);
    return copy.getImageData(0, 0, c.width, c.height);
  },
  /** Stream `id`'s decoded voice so far as 16-bit samples at the decoder's rate (sample 0 at the epoch). */
  voice: async (id) => {
    const v = streams.get(id)?.voice;
    if (!v) return null;
    await v.flush();
    return { rate: v.rate, errors: v.errors, samples: Array.from(v.samples(), (x) => Math.round(x * 32768)) };
  },
  /** Stream `id`'s playout: max |A/V offset| per second of voice heard, the jitter buffer, the delay. */
  playout: (id) => {
    const s = streams.get(id);
    if (!s) return null;
    const p = s.playout;
    return {
      running: audioOut.running(), audioPackets: s.audioPackets, avPerSecond: [...p.av.entries()].sort((a, b) => a[0] - b[0]),
      avMs: p.avNow, bufferMs: p.bufferMs, levelDb: p.levelDb, latencyMs: playoutLatency(s),
      rebuffers: p.rebuffers, shrinks: p.shrinks, lateAudio: p.lateAudio,
    };
  },
  /** Decode + render benchmark of stream `id` over its queued frames (see Tile.bench). */
  bench: (id, n = 300, textured = true) => streams.get(id)?.tile?.bench(n, textured) ?? null,
};

connect();
requestAnimationFrame(frame);
