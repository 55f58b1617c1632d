// One tile per stream: the model built from the stream header, a short
// queue of decoded frames, and drawing at the display's rate by
// interpolating the FCPs between the two frames around the playout time,
// which is the time of the voice being heard when there is one (playout.js).

import { FaceModel } from './model.js';
import { GlRenderer, CanvasRenderer } from './render.js';
import { paletteOf } from './palette.js';
import { Bank } from './bank.js';

const QUEUE = 64;
const MAX_DRAWS_PER_S = 30;

export class Tile {
  constructor(stream) {
    this.el = document.createElement('section');
    this.el.className = 'tile';
    this.el.dataset.stream = String(stream.id);
    this.canvas = document.createElement('canvas');
    this.label = document.createElement('span');
    this.label.className = 'name';
    this.state = document.createElement('span');
    this.state.className = 'state';
    this.state.hidden = true;
    this.stats = document.createElement('pre');
    this.stats.className = 'stats';
    this.el.append(this.canvas, this.label, this.state, this.stats);
    this.stream = stream;
    this.queue = [];
    this.playout = stream.playout;
    this.renderMs = [];
    this.renders = 0;
    this.lastDraw = -Infinity;
    this.lastKey = null;
    this.bank = null;
    this.badPatches = 0;
  }

  /** A (new) stream header: new model, new keyframe, empty queue. */
  setStream(header, codecHeader) {
    this.label.textContent = this.stream.name;
    this.queue = [];
    this.lastKey = null;
    this.fps = header.fps > 0 ? header.fps : 25;
    const w = header.width || 640;
    const h = header.height || 480;
    // A canvas keeps its first context type: a fresh canvas per header.
    const fresh = this.canvas.cloneNode();
    this.canvas.replaceWith(fresh);
    this.canvas = fresh;
    // The tile keeps the stream's shape; the canvas its device pixels.
    this.el.style.setProperty('--aspect', String(w / h));
    this.canvas.width = w;
    this.canvas.height = h;
    this.fitCanvas();
    this.resizer?.disconnect();
    if (typeof ResizeObserver !== 'undefined') {
      this.resizer = new ResizeObserver(() => this.fitCanvas());
      this.resizer.observe(this.canvas);
    }
    try {
      this.model = new FaceModel(codecHeader.model.fcps, w, h);
      // A new header starts an empty bank: the relay replays the stream's patches after it.
      this.bank = new Bank(this.model, codecHeader.model);
    } catch (e) {
      this.model = null;
      this.bank = null;
      this.setState(`cannot build the face model: ${e.message}`);
      return;
    }
    try {
      this.renderer = new GlRenderer(this.canvas, this.model);
      this.gl = true;
    } catch {
      this.renderer = new CanvasRenderer(this.canvas, this.model);
      this.gl = false;
    }
    if (header.keyframeJpeg) this.setKeyframe(header.keyframeJpeg, null);
    this.setState('');
  }

  /**
   * The texture: a JPEG covering the frame rectangle `rect` = [x, y, w, h]
   * (format 2's keyframe blob), or the whole frame (null: format 1's header).
   */
  setKeyframe(jpeg, rect) {
    const { renderer, model } = this;
    if (!renderer || !model) return;
    createImageBitmap(new Blob([jpeg], { type: 'image/jpeg' })).then(
      (b) => {
        // The cartoon wears the sender's tones (the canvas fallback too).
        this.palette = paletteOf(model, b, rect);
        renderer.setPalette(this.palette);
        if (this.gl) renderer.setKeyframe(b, rect);
        this.lastKey = null;
      },
      () => this.setState('keyframe is not a JPEG: cartoon only'),
    );
  }

  /**
   * An appearance patch (bank.js) for this stream's bank, first drawn at frame
   * `at`; a corrupt one is counted and skipped.
   */
  addPatch(p, at) {
    if (!this.bank) return;
    try {
      this.bank.add(p, at);
      this.lastKey = null;
    } catch {
      this.badPatches++;
    }
  }

  /** What the bank draws over the textured face for `fcps` (none in cartoon mode). */
  overlays(fcps, textured) {
    return textured && this.bank ? this.bank.overlays(fcps) : [];
  }

  /** Sizes the canvas's buffer to its CSS box × devicePixelRatio and redraws. */
  fitCanvas() {
    const box = this.canvas.getBoundingClientRect();
    if (!box.width || !box.height) return;
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(box.width * dpr));
    const h = Math.max(1, Math.round(box.height * dpr));
    if (this.canvas.width === w && this.canvas.height === h) return;
    this.canvas.width = w;
    this.canvas.height = h;
    this.lastKey = null;
  }

  setState(text) {
    this.stateText = text;
    this.state.hidden = !text;
    this.state.textContent = text;
  }

  /**
   * A decoded frame and its stream time (ms); `fresh` when it came in its own
   * packet (not a held frame a later packet declared unchanged, which may be
   * a second old by design and says nothing about the link).
   */
  push(frame, streamMs, fresh) {
    if (fresh) {
      // Drawn between this frame and the next: the next must be in by then.
      this.playout.observe(streamMs, 1000 / this.fps);
      this.playout.faceArrived(streamMs, 1000 / this.fps);
    }
    this.queue.push({ t: streamMs, fcps: frame.fcps });
    if (this.queue.length > QUEUE) this.queue.shift();
    if (this.stateText) this.setState('');
  }

  draw(now, cartoon) {
    if (!this.model || !this.queue.length) return;
    // At most MAX_DRAWS_PER_S: the stream has 25-30 frames a second, and a
    // software-rendered page (no GPU) must leave the CPU to the voice's decoder.
    if (now - this.lastDraw < 1000 / MAX_DRAWS_PER_S) return;
    const { t, audio } = this.playout.faceTime(now);
    const q = this.queue;
    let a = q[0], b = q[0];
    for (let i = 0; i < q.length; i++) {
      if (q[i].t <= t) a = q[i];
      if (q[i].t >= t) { b = q[i]; break; }
      b = q[i];
    }
    const span = b.t - a.t;
    const k = span > 0 ? Math.min(Math.max((t - a.t) / span, 0), 1) : 1;
    // The time the face drawn shows (the last frame's when the next is not in yet).
    this.playout.drawn(span > 0 ? a.t + k * span : Math.min(t, a.t), audio, q[q.length - 1].t >= t);
    const textured = !cartoon && this.renderer.canTexture;
    // What is on the canvas: the page's mode control shows this.
    this.drawnTextured = textured;
    const key = `${a.t}:${b.t}:${k.toFixed(3)}:${textured}:${this.bank?.version}`;
    if (key === this.lastKey) return;
    this.lastKey = key;
    this.lastDraw = now;
    const t0 = performance.now();
    const fcps = a.fcps.map((p, i) => [p[0] + (b.fcps[i][0] - p[0]) * k, p[1] + (b.fcps[i][1] - p[1]) * k]);
    this.renderer.draw(this.model.pose(fcps), textured, this.overlays(fcps, textured));
    this.renderMs.push(performance.now() - t0);
    if (this.renderMs.length > 120) this.renderMs.shift();
    this.renders++;
  }

  /**
   * Throughput benchmark: poses and draws `n` queued frames back to back,
   * then waits for the GPU once; ms per frame (pose, draw, GPU) and of the pose alone.
   */
  bench(n, textured) {
    const q = this.queue;
    if (!this.model || !q.length) return null;
    this.renderer.finish();
    let t0 = performance.now();
    for (let i = 0; i < n; i++) this.model.pose(q[i % q.length].fcps);
    const poseMs = (performance.now() - t0) / n;
    t0 = performance.now();
    const tex = textured && this.renderer.canTexture;
    for (let i = 0; i < n; i++) {
      const f = q[i % q.length].fcps;
      this.renderer.draw(this.model.pose(f), tex, this.overlays(f, tex));
    }
    this.renderer.finish();
    this.lastKey = null;
    return { frames: n, poseMs, renderMs: (performance.now() - t0) / n, textured: textured && this.renderer.canTexture };
  }

  showStats(text) {
    this.stats.hidden = !text;
    this.stats.textContent = text;
  }

  /** Pose + draw time per rendered frame (mean of the last 120), renders so far. */
  perf() {
    const r = this.renderMs;
    return {
      renderMs: r.length ? r.reduce((s, x) => s + x, 0) / r.length : 0,
      renders: this.renders,
      webgl: !!this.gl,
      textured: !!this.renderer?.canTexture,
      drawnTextured: !!this.drawnTextured,
      palette: this.palette ?? null,
      canvas: [this.canvas.width, this.canvas.height],
      patches: this.bank?.size ?? 0,
      badPatches: this.badPatches,
    };
  }
}
