// FAP → FCP synthesis (proto/SPEC.md §7), in doubles like crates/fap's
// `NeutralModel::faps_to_fcps`, rounded to f32 at the end.

import { unitOf } from './channels.js';

// [point id, x FAP, x sign, y FAP, y sign]: the tracked points' channels.
const RULES = [
  [1, 72, 1, 51, 1], [2, 15, -1, 52, -1], [3, 54, -1, 60, -1], [23, 53, 1, 59, -1],
  [6, 74, 1, 20, 1], [24, 73, 1, 19, 1], [7, 76, 1, 22, -1], [25, 75, 1, 21, -1],
  [10, 38, 1, 32, -1], [28, 37, -1, 31, -1], [11, 78, 1, 36, -1], [29, 77, 1, 35, -1],
];

// How much of the lower lip's image-vertical motion outline points 12–20 follow.
const JAW = { 13: 0.15, 19: 0.15, 14: 0.45, 18: 0.45, 15: 0.8, 17: 0.8, 16: 1 };

/** Image px → face-frame px. */
export function toFace(frame, p) {
  const [ux, uy] = frame.axis;
  const dx = p[0] - frame.origin[0];
  const dy = p[1] - frame.origin[1];
  return [dx * ux + dy * uy, -dx * uy + dy * ux];
}

/** Face-frame px → image px. */
export function toImage(frame, f) {
  const [ux, uy] = frame.axis;
  return [frame.origin[0] + f[0] * ux - f[1] * uy, frame.origin[1] + f[0] * uy + f[1] * ux];
}

/** Pixels per unit of a FAPU (AU has no size: 1). */
function pxPerUnit(fapu, unit) {
  const x0 = { MNS: fapu.mns0, MW: fapu.mw0, ENS: fapu.ens0, ES: fapu.es0, IRISD: fapu.irisd0 }[unit];
  return x0 === undefined ? 1 : x0 / 1024;
}

/**
 * The 29 FCPs (image px, f32-rounded, index 0 = FCP 1) that FAP values describe.
 * @param model {fcps, frame:{origin, axis}, fapu, noseDepth}
 * @param faps Int32Array indexed by FAP number
 */
export function fapsToFcps(model, faps) {
  const { frame, fapu } = model;
  const n = model.neutralFace ?? (model.neutralFace = model.fcps.map((p) => toFace(frame, p)));
  const d = Array.from({ length: 29 }, () => [0, 0]);
  const px = (fap) => faps[fap] * pxPerUnit(fapu, unitOf(fap));
  for (const [id, fx, sx, fy, sy] of RULES) d[id - 1] = [sx * px(fx), sy * px(fy)];
  const depth = model.noseDepth;
  d[21] = [depth * Math.tan(faps[49] * 1e-5), depth * Math.tan(faps[48] * 1e-5)];
  d[3] = d[0];
  d[4] = d[1];
  const [ux, uy] = frame.axis;
  const lower = d[1][0] * uy + d[1][1] * ux;
  for (let id = 12; id <= 20; id++) {
    const w = (JAW[id] ?? 0) * lower;
    d[id - 1] = [uy * w, ux * w];
  }
  const theta = -faps[50] * 1e-5;
  const s = Math.exp(faps[71] * 1e-5);
  const es = pxPerUnit(fapu, 'ES');
  const zr = s * Math.cos(theta);
  const zi = s * Math.sin(theta);
  const t = [faps[69] * es, faps[70] * es];
  const out = new Array(29);
  for (let i = 0; i < 29; i++) {
    const a = [n[i][0] + d[i][0], n[i][1] + d[i][1]];
    const b = [zr * a[0] - zi * a[1] + t[0], zi * a[0] + zr * a[1] + t[1]];
    const p = toImage(frame, b);
    out[i] = [Math.fround(p[0]), Math.fround(p[1])];
  }
  return out;
}
