// 2-D helpers of crates/receiver/src/geom.rs: points are [x, y] arrays.

export const add = (a, b) => [a[0] + b[0], a[1] + b[1]];
export const sub = (a, b) => [a[0] - b[0], a[1] - b[1]];
export const scale = (a, k) => [a[0] * k, a[1] * k];
export const dot = (a, b) => a[0] * b[0] + a[1] * b[1];
export const len = (a) => Math.sqrt(dot(a, a));
export const lerp = (a, b, t) => [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t];

/** Unit vector, or `fallback` for a (near) zero vector. */
export function unitOr(a, fallback) {
  const l = len(a);
  return l > 1e-6 && Number.isFinite(l) ? scale(a, 1 / l) : fallback;
}

/** Twice the signed area of abc; > 0 is the model's front orientation. */
export const cross3 = (a, b, c) => (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]);

/** Even-odd point-in-polygon test. */
export function insidePolygon(p, poly) {
  let inside = false;
  for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
    const a = poly[i];
    const b = poly[j];
    if ((a[1] > p[1]) !== (b[1] > p[1]) && p[0] < ((b[0] - a[0]) * (p[1] - a[1])) / (b[1] - a[1]) + a[0]) {
      inside = !inside;
    }
  }
  return inside;
}

/** Absolute area of a simple polygon. */
export function polygonArea(poly) {
  let s = 0;
  for (let i = 0; i < poly.length; i++) {
    const a = poly[i];
    const b = poly[(i + 1) % poly.length];
    s += a[0] * b[1] - b[0] * a[1];
  }
  return Math.abs(s) * 0.5;
}

/** q = target + z·(p − origin), z complex (scale and rotation). */
export class Similarity {
  constructor(origin, target, z) {
    this.origin = origin;
    this.target = target;
    this.z = z;
  }

  static identity(origin) {
    return new Similarity(origin, origin, [1, 0]);
  }

  apply(p) {
    const d = sub(p, this.origin);
    const [zr, zi] = this.z;
    return add(this.target, [zr * d[0] - zi * d[1], zi * d[0] + zr * d[1]]);
  }

  invert(q) {
    const d = sub(q, this.target);
    const [zr, zi] = this.z;
    const n = zr * zr + zi * zi;
    return add(this.origin, [(zr * d[0] + zi * d[1]) / n, (zr * d[1] - zi * d[0]) / n]);
  }

  scale() {
    return len(this.z);
  }
}
