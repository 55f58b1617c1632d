// The cartoon's tones from the keyframe, as crates/receiver/src/palette.rs.

import { Region } from './model.js';

/** Stock colours (render.rs `region_colour`), Region order. */
export const STOCK = Object.freeze([[52, 60, 78], [238, 190, 160], [226, 172, 142], [178, 70, 82], [198, 88, 98], [72, 18, 28], [246, 244, 238], [86, 58, 40]]);

// `Texture::sample`, clamped to `area` (an old stream's crop: its edge repeats).
function sampler(data, w, h, area) {
  const [ax, ay, aw, ah] = area;
  return (x, y) => {
    x = Math.min(Math.max(x, ax), ax + aw - 1);
    y = Math.min(Math.max(y, ay), ay + ah - 1);
    const x0 = Math.floor(x), y0 = Math.floor(y);
    const fx = Math.floor((x - x0) * 256), fy = Math.floor((y - y0) * 256);
    const dx = x0 + 1 < w ? 1 : 0, dy = y0 + 1 < h ? w : 0;
    const i = y0 * w + x0;
    const out = [0, 0, 0];
    for (let c = 0; c < 3; c++) {
      const at = (k) => data[k * 4 + c];
      const top = at(i) * (256 - fx) + at(i + dx) * fx;
      const bot = at(i + dy) * (256 - fx) + at(i + dy + dx) * fx;
      out[c] = (top * (256 - fy) + bot * fy + 32768) >>> 16;
    }
    return out;
  };
}

/** Region colours from RGBA `data` (w × h) under the neutral mesh. */
export function paletteFrom(model, data, w, h, area = [0, 0, w, h]) {
  const sample = sampler(data, w, h, area);
  const sx = w / model.width, sy = h / model.height;
  const v = model.neutralMesh.vertices.map((p) => [(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5]);
  const ir = model.neutralMesh.irises;
  const eyeLine = Math.min((ir[0].centre[1] + 0.5) * sy - 0.5, (ir[1].centre[1] + 0.5) * sy - 0.5);
  const sums = STOCK.map(() => [0, 0, 0, 0]);
  const f = Math.fround;
  model.triangles.forEach((t, k) => {
    const r = model.regions[k];
    const p = t.map((i) => v[i]);
    const c = [f((p[0][0] + p[1][0] + p[2][0]) / 3), f((p[0][1] + p[1][1] + p[2][1]) / 3)];
    let wanted = r === Region.Skin || r === Region.Nose || r === Region.UpperLip || r === Region.LowerLip || r === Region.Brow;
    if (r === Region.Background) wanted = c[1] < eyeLine && t.some((i) => model.labels[i].startsWith('ring'));
    if (!wanted) return;
    for (const q of [c, ...p.map((x) => [(c[0] + x[0]) * 0.5, (c[1] + x[1]) * 0.5])]) {
      const s = sample(q[0], q[1]);
      for (let ch = 0; ch < 3; ch++) sums[r][ch] += s[ch];
      sums[r][3]++;
    }
  });
  return sums.map((s, r) => (s[3] > 0 ? [0, 1, 2].map((ch) => Math.min(255, Math.max(0, Math.round(s[ch] / s[3])))) : STOCK[r]));
}

/** The palette of a keyframe bitmap covering `rect` (null: the frame). */
export function paletteOf(model, bitmap, rect) {
  if (typeof OffscreenCanvas === 'undefined') return STOCK;
  const [x, y, w, h] = rect && rect[2] > 0 && rect[3] > 0 ? rect : [0, 0, model.width, model.height];
  const ctx = new OffscreenCanvas(model.width, model.height).getContext('2d', { willReadFrequently: true });
  ctx.drawImage(bitmap, x, y, w, h);
  return paletteFrom(model, ctx.getImageData(0, 0, model.width, model.height).data, model.width, model.height, [x, y, w, h]);
}
