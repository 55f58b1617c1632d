// Appearance patches (proto/SPEC.md §4.8, issue 29): the packet's fields and
// its samples. A patch is a small grey picture of the mouth or an eye at one
// FAP state, in the neutral frame's pixels; a receiver draws the nearest one
// over that region, warped by the mesh (crates/receiver/src/bank.rs, and
// `Bank` below, with render.js drawing it).

import { Reader, DecodeError } from './postcard.js';
import { RangeDecoder, SymbolModel } from './range.js';
import { fapsToFcps } from './mapping.js';
import { Region } from './model.js';

/** Bank slots a stream may use (a patch replaces its slot's previous one). */
export const BANK_SLOTS = 16;
const MAX_KEY = 16;
const MAX_SIDE = 128;

const unzigzag = (v) => (v % 2 ? -(v + 1) / 2 : v / 2);

/** A patch packet after its 0x12 tag (`r` at byte 1); the samples stay coded. */
export function parsePatch(bytes) {
  const r = new Reader(bytes, 1);
  const slot = r.u8();
  if (slot >= BANK_SLOTS) throw new DecodeError(1, `patch slot ${slot} (0..${BANK_SLOTS})`);
  const region = r.u8();
  if (region > 2) throw new DecodeError(2, `patch region ${region} (0 mouth, 1, 2 eyes)`);
  const frame = r.u32();
  const n = r.u8();
  if (n > MAX_KEY) throw new DecodeError(r.pos - 1, `patch state of ${n} FAPs (at most ${MAX_KEY})`);
  const key = [];
  for (let i = 0; i < n; i++) {
    const f = r.u8();
    if (f < 1 || f > 78 || key.some(([g]) => g === f)) throw new DecodeError(r.pos - 1, `patch state names FAP ${f} (unknown or twice)`);
    key.push([f, unzigzag(r.u32())]);
  }
  const origin = [unzigzag(r.u32()), unzigzag(r.u32())];
  const size = [r.u32(), r.u32()];
  if (size.some((s) => s < 1 || s > MAX_SIDE)) throw new DecodeError(r.pos, `patch of ${size[0]}x${size[1]} samples (1..=${MAX_SIDE} each)`);
  const pitch = r.u8();
  const step = r.u8();
  if (pitch === 0 || step < 1 || step > 64) throw new DecodeError(r.pos, `patch pitch ${pitch} / step ${step}`);
  return { type: 'patch', format: 2, slot, region, frame, key, origin, size, pitch, step, data: bytes.subarray(r.pos) };
}

function med(a, b, c) {
  if (c >= Math.max(a, b)) return Math.min(a, b);
  if (c <= Math.min(a, b)) return Math.max(a, b);
  return a + b - c;
}

/** The patch's luma samples, row by row (Uint8Array of w·h); throws on a corrupt patch. */
export function patchPixels(p) {
  const [w, h] = p.size;
  const s = p.step;
  const top = Math.floor((255 + Math.floor(s / 2)) / s);
  const mid = Math.floor(128 / s);
  const dec = new RangeDecoder(p.data);
  const model = new SymbolModel();
  const q = new Int32Array(w * h);
  for (let i = 0; i < w * h; i++) {
    const x = i % w;
    const y = (i - x) / w;
    let pred;
    if (i === 0) pred = mid;
    else if (y === 0) pred = q[i - 1];
    else if (x === 0) pred = q[i - w];
    else pred = med(q[i - 1], q[i - w], q[i - w - 1]);
    const v = pred + model.decode(dec);
    if (v < 0 || v > top) throw new DecodeError(0, 'patch samples out of range (corrupt patch)');
    q[i] = v;
  }
  if (dec.overran()) throw new DecodeError(0, 'patch data cut off');
  return Uint8Array.from(q, (v) => Math.min(255, v * s));
}

// FCP ids (1-based) whose head-relative positions say how a region looks
// (crates/receiver/src/bank.rs `region_fcps`): nearness is their mean distance.
const REGION_FCPS = [[1, 2, 3, 4, 5, 23], [6, 7], [24, 25]];

/**
 * A patch is drawn only while its state is within this share of the
 * inter-ocular distance of the current one (`receiver::bank::FIT_IOD`):
 * further away its warp stretches a small mouth over a big one.
 */
export const FIT_IOD = 0.06;

function distance(r, a, b) {
  const ids = REGION_FCPS[r];
  return ids.reduce((s, i) => s + Math.hypot(a[i - 1][0] - b[i - 1][0], a[i - 1][1] - b[i - 1][1]), 0) / ids.length;
}

/** `fcps` with the head motion undone: the face's own frame, where states are compared. */
function normalised(model, fcps) {
  const sim = model.headMotion(fcps);
  return fcps.map((p) => sim.invert(p));
}

/**
 * Which triangles each region's patches draw (mouth, right eye, left eye),
 * as `region_triangles` in crates/receiver/src/bank.rs: the lips and the
 * mouth's inside; an eye's opening and the lid triangles sharing an edge with it.
 */
export function regionTriangles(model) {
  const nv = model.neutralMesh.vertices;
  const bridgeX = model.neutralFcp[20][0];
  const centre = (t) => (nv[t[0]][0] + nv[t[1]][0] + nv[t[2]][0]) / 3;
  const R = Region;
  const mouth = model.regions.map((r) => r === R.UpperLip || r === R.LowerLip || r === R.MouthInside);
  const eye = (right) => {
    const open = model.triangles.map((t, k) => model.regions[k] === R.EyeWhite && (centre(t) < bridgeX) === right);
    const ring = new Uint8Array(nv.length);
    model.triangles.forEach((t, k) => { if (open[k]) for (const i of t) ring[i] = 1; });
    return model.triangles.map((t, k) => open[k] || (model.regions[k] === R.Skin
      && t.filter((i) => ring[i]).length >= 2 && (centre(t) < bridgeX) === right));
  };
  return [mouth, eye(true), eye(false)];
}

/**
 * One stream's bank (crates/receiver/src/bank.rs): the last patch of every
 * slot, each with its samples, where the mesh at its state puts every vertex
 * in its sample grid, and its state; in texture mode the nearest patch of
 * each region is drawn over that region, exactly as the native receiver does.
 */
export class Bank {
  /** @param model the stream's FaceModel; @param neutral the codec header's model (FAP → FCP) */
  constructor(model, neutral) {
    this.model = model;
    this.neutral = neutral;
    this.slots = new Array(BANK_SLOTS).fill(null);
    this.triangles = regionTriangles(model);
    this.neutralShape = normalised(model, model.neutralFcp);
    this.fit = FIT_IOD * model.iod;
    /** Bumped on every change, so a tile knows to redraw. */
    this.version = 0;
  }

  get size() {
    return this.slots.filter(Boolean).length;
  }

  /**
   * Stores a parsed patch in its slot; throws (bank unchanged) on a corrupt
   * one. `at`: the first frame it can be drawn at (what `salam render` replays by).
   */
  add(p, at = p.frame) {
    const pixels = patchPixels(p);
    const faps = new Int32Array(79);
    for (const [f, v] of p.key) faps[f] = v;
    const fcps = fapsToFcps(this.neutral, faps);
    const mesh = this.model.pose(fcps);
    // Sample i sits at origin + (i + ½)·pitch/4 − ½ (SPEC §4.8).
    const k = 4 / Math.max(p.pitch, 1);
    const coords = mesh.vertices.map((v) => [(v[0] + 0.5 - p.origin[0]) * k - 0.5, (v[1] + 0.5 - p.origin[1]) * k - 0.5]);
    this.slots[p.slot] = { patch: p, pixels, coords, shape: normalised(this.model, fcps), at, id: ++this.version };
  }

  /** What the bank holds: [{slot, region, frame, at}]. */
  list() {
    return this.slots.filter(Boolean).map((e) => ({ slot: e.patch.slot, region: e.patch.region, frame: e.patch.frame, at: e.at }));
  }

  /** The entry of region `r` nearest the normalised `shape`, unless frame 1 is at least as near or it is beyond FIT_IOD. */
  nearest(r, shape) {
    const base = distance(r, shape, this.neutralShape);
    let best = null;
    let bestD = Infinity;
    for (const e of this.slots) {
      if (!e || e.patch.region !== r) continue;
      const d = distance(r, shape, e.shape);
      if (d < base && d <= this.fit && d < bestD) {
        best = e;
        bestD = d;
      }
    }
    return best;
  }

  /** What to draw over the keyframe for these FCPs: [{entry, triangles}] per region a patch wins. */
  overlays(fcps) {
    if (!this.size) return [];
    const shape = normalised(this.model, fcps);
    const out = [];
    for (let r = 0; r < 3; r++) {
      const e = this.nearest(r, shape);
      if (e) out.push({ entry: e, triangles: this.triangles[r] });
    }
    return out;
  }
}
