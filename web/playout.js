// When each stream's face and voice are shown: one playout clock per stream
// (stream time + a delay = the moment on performance.now()'s clock it is
// seen and heard), the voice scheduled on the AudioContext at those moments
// (the scheduled buffers are the jitter buffer), and the face drawn at the
// time of the sample being heard, so lips and voice agree however unevenly
// the packets come. The delay is the largest lateness seen lately plus a
// margin: it grows at once when a packet would have been late, and shrinks
// when the last seconds needed much less (a stall that passed, a late
// joiner's replay burst); the voice then skips the overlap once.

/** Extra delay over the latest arrival seen (ms): scheduling and decode jitter. */
const MARGIN_MS = 40;
/** How far back the lateness is remembered before the delay may shrink (ms). */
const WINDOW_MS = 2000;
/** Frames this close to the end of the last one (s) are played right after it. */
const SNAP_S = 0.01;
/** The delay shrinks when it is this much over what the window needs (ms). */
const SHRINK_MS = 60;

/** The page's one AudioContext: created at load, running after the first click (browsers ask a gesture). */
export class AudioOut {
  constructor() {
    const AC = globalThis.AudioContext || globalThis.webkitAudioContext;
    this.ctx = AC ? new AC({ latencyHint: 'interactive' }) : null;
  }

  /** True when scheduled sound is heard. */
  running() {
    return !!this.ctx && this.ctx.state === 'running';
  }

  /** Unmutes; call from a user gesture. */
  resume() {
    if (this.ctx && this.ctx.state !== 'running') this.ctx.resume().catch(() => {});
  }

  /** The context time whose sample is heard at performance time `p` (output latency included). */
  ctxAt(p) {
    const ts = this.ctx.getOutputTimestamp ? this.ctx.getOutputTimestamp() : null;
    if (ts && ts.performanceTime > 0) return ts.contextTime + (p - ts.performanceTime) / 1000;
    return this.ctx.currentTime - (this.ctx.outputLatency || 0) + (p - performance.now()) / 1000;
  }
}

/** One stream's playout: its delay, its scheduled voice, and what the overlay shows. */
export class StreamPlayout {
  constructor(out) {
    this.out = out;
    this.reset();
  }

  /** A (re)started stream: no delay yet, nothing scheduled. */
  reset() {
    this.delay = null; // perf ms at which stream time 0 is seen and heard, minus stream ms
    this.seen = []; // [perf ms, needed delay]
    this.nodes = []; // scheduled voice: {ms (stream), ctx (start), dur (s), db}
    this.startedAt = performance.now();
    this.rebuffers = 0;
    this.shrinks = 0;
    this.end = 0; // context time the last scheduled voice ends
    this.lateAudio = 0;
    this.av = new Map(); // stream second -> max |A/V offset| ms that second
    this.avNow = NaN;
    this.levelDb = -Infinity;
    this.bufferMs = 0;
    this.firstAudioMs = null;
    this.heardMs = 0;
    this.heardAt = null; // performance time heardMs was heard at, null in a pause
  }

  /** Something that must be shown by stream time `streamMs` + `ahead` ms has arrived now. */
  observe(streamMs, ahead) {
    const now = performance.now();
    const need = now - streamMs + ahead + MARGIN_MS;
    this.seen.push([now, need]);
    while (this.seen.length && this.seen[0][0] < now - WINDOW_MS) this.seen.shift();
    if (this.delay === null || need > this.delay) {
      if (this.delay !== null) this.rebuffers++;
      this.delay = need;
    }
  }

  /** Lowers the delay when the whole window needed much less. */
  maybeShrink(now) {
    if (this.delay === null || !this.seen.length || now - this.seen[0][0] < WINDOW_MS / 2) return;
    const need = Math.max(...this.seen.map((x) => x[1]));
    if (this.delay - need > SHRINK_MS) {
      this.delay = need;
      this.shrinks++;
    }
  }

  /**
   * One decoded audio frame starting at stream time `streamMs` (mono
   * samples at `rate`): scheduled to be heard at streamMs + delay.
   */
  play(streamMs, samples, rate) {
    this.observe(streamMs, 0);
    if (!this.out.running()) return;
    const ctx = this.out.ctx;
    const dur = samples.length / rate;
    let at = this.out.ctxAt(streamMs + this.delay);
    // Back to back with the frame before when the clocks' mapping wobbles by a few ms: no click.
    if (this.end > 0 && Math.abs(at - this.end) < SNAP_S) at = this.end;
    let skip = 0;
    // Not before what is already scheduled (after a shrink), nor in the past.
    const earliest = Math.max(ctx.currentTime + 0.005, this.end);
    if (at < earliest) {
      // Decoded after its moment, or overlapping: play the rest of it, on time.
      skip = earliest - at;
      at = earliest;
      if (skip > 0.001) this.lateAudio++;
      if (skip >= dur) return;
    }
    const buf = ctx.createBuffer(1, samples.length, rate);
    buf.copyToChannel(samples, 0);
    const node = ctx.createBufferSource();
    node.buffer = buf;
    node.connect(ctx.destination);
    node.start(at, skip);
    this.end = at + dur - skip;
    let e = 0;
    for (const v of samples) e += v * v;
    const db = 10 * Math.log10(e / samples.length || 1e-30);
    this.nodes.push({ ms: streamMs + skip * 1000, ctx: at, dur: dur - skip, db });
    if (this.firstAudioMs === null) this.firstAudioMs = streamMs;
  }

  /** Stream time (ms) of the voice heard at performance time `now`, or null in a pause. */
  heard(now) {
    if (!this.out.running() || !this.nodes.length) {
      this.bufferMs = 0;
      this.levelDb = -Infinity;
      this.heardAt = null;
      return null;
    }
    const c = this.out.ctxAt(now);
    while (this.nodes.length && this.nodes[0].ctx + this.nodes[0].dur < c) this.nodes.shift();
    const n = this.nodes[0];
    const last = this.nodes[this.nodes.length - 1];
    this.bufferMs = last ? Math.max(0, (last.ctx + last.dur - c) * 1000) : 0;
    if (!n || n.ctx > c) {
      this.levelDb = -Infinity;
      this.heardAt = null;
      return null;
    }
    this.levelDb = n.db;
    this.heardMs = n.ms + (c - n.ctx) * 1000;
    this.heardAt = now;
    return this.heardMs;
  }

  /**
   * The stream time to draw the face at, at performance time `now`: the
   * voice's when it is heard, else the playout clock's.
   */
  faceTime(now) {
    this.maybeShrink(now);
    const a = this.heard(now);
    if (a !== null) return { t: a, audio: a };
    return { t: now - (this.delay ?? 0), audio: null };
  }

  /**
   * The face drawn shows stream time `face` while the voice heard is at
   * `audio`; `known` is false when no frame at or after the voice's time is
   * in (a still face the sender has not yet declared, or a late one: a late
   * one is counted when it comes, in faceArrived).
   */
  drawn(face, audio, known) {
    if (audio === null || !known) {
      this.avNow = NaN;
      return;
    }
    this.avNow = face - audio;
    this.keepAv(audio, this.avNow);
  }

  /** A changed face frame of stream time `streamMs` came now: if the voice is already past it, the lips were late by that much. */
  faceArrived(streamMs, frameMs) {
    if (this.heardAt === null) return;
    const audio = this.heardMs + (performance.now() - this.heardAt);
    const late = audio - streamMs - frameMs;
    if (late > 0) this.keepAv(audio, -late);
  }

  keepAv(audio, offset) {
    const sec = Math.floor((audio - (this.firstAudioMs ?? audio)) / 1000);
    this.av.set(sec, Math.max(this.av.get(sec) ?? 0, Math.abs(offset)));
  }
}
