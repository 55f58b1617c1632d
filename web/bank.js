// Appearance patches (proto/SPEC.md §4.8, issue 29): the packet's fields and
// its samples. A patch is a small grey picture of the mouth or an eye at one
// FAP state, in the neutral frame's pixels; a receiver draws the nearest one
// over that region, warped by the mesh (crates/receiver/src/bank.rs; this
// page does not draw them yet).

import { Reader, DecodeError } from './postcard.js';
import { RangeDecoder, SymbolModel } from './range.js';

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
