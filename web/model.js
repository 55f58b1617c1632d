// The deformable 2-D face model of crates/receiver/src/model.rs, ported line
// for line (same vertex order, same rules, same fold guard), so a page shows
// the mesh `salam render`/`view` computes: web/test/model.test.js checks every
// vertex against `salam mesh` within 0.01 px. Computed here from the stream
// header's neutral FCPs rather than sent in the header: the rig is a pure
// function of those 29 points and the frame size, so sending it would only
// cost every stream header a few kB and fix today's rig into the format.

import { add, sub, scale, dot, len, lerp, unitOr, cross3, insidePolygon, polygonArea, Similarity } from './geom.js';
import { delaunay, enforceEdges } from './triangulate.js';

const fcp = (id) => id - 1;
const iodOf = (p) => Math.hypot(p[8][0] - p[26][0], p[8][1] - p[26][1]);

/** Least doubled signed area of a posed triangle, in IOD². */
export const MIN_AREA2 = 1e-5;
const LIP_GAP = 0.004;
const UNTANGLE_ROUNDS = 8;
const LOCAL_ROUNDS = 3;
const BISECTION_STEPS = 8;

/** Triangle regions (crates/receiver's `Region`), for the cartoon colours. */
export const Region = Object.freeze({
  Background: 0, Skin: 1, Nose: 2, UpperLip: 3, LowerLip: 4, MouthInside: 5, EyeWhite: 6, Brow: 7,
});
// Vertex rules: Tied(j) is encoded as j ≥ 0.
const FEATURE = -1, FIELD = -2, RIGID = -3, FIXED = -4;

const SIDES = [
  { upper: fcp(6), lower: fcp(7), inner: fcp(8), outer: fcp(9), browIn: fcp(10), browOut: fcp(11), tag: 'r' },
  { upper: fcp(24), lower: fcp(25), inner: fcp(26), outer: fcp(27), browIn: fcp(28), browOut: fcp(29), tag: 'l' },
];
const CONTROLS = [1, 2, 3, 23, 6, 7, 24, 25, 10, 11, 28, 29, 22].map(fcp);

class Pusher {
  constructor(record) {
    this.pts = [];
    this.record = record;
    this.labels = [];
    this.tied = [];
    this.tris = [];
    this.polys = [];
  }

  push(p, label) {
    this.pts.push(p);
    if (this.record) this.labels.push(label);
    return this.pts.length - 1;
  }

  tiedTo(p, j) {
    const i = this.push(p, `fcp${j + 1}`);
    if (this.record) this.tied.push([i, j]);
    return i;
  }

  strip(a, b, region) {
    if (!this.record) return;
    const n = a.length - 1;
    this.tris.push([[a[0], a[1], b[1]], region]);
    for (let k = 1; k < n; k++) {
      this.tris.push([[a[k], a[k + 1], b[k]], region]);
      if (k + 1 < n) this.tris.push([[a[k + 1], b[k + 1], b[k]], region]);
    }
  }
}

const ease = (t) => t * (2 - t);
function curve(k, a, t, eu, ev) {
  const d = sub(a, k);
  return add(k, add(scale(eu, dot(d, eu) * t), scale(ev, dot(d, ev) * ease(t))));
}
function perpDown(u) {
  const v = [-u[1], u[0]];
  return v[1] < 0 ? [-v[0], -v[1]] : v;
}

function layoutFeatures(pu, c, n, f) {
  const r = c[fcp(3)], l = c[fcp(23)], t = c[fcp(1)], b = c[fcp(2)];
  let eu = unitOr(sub(l, r), [1, 0]);
  let ev = perpDown(eu);
  const dir = unitOr(sub(b, t), ev);
  const tb = Math.max(dot(sub(b, t), dir), 0);
  const need = f.ul + f.ll + f.lipGap;
  const k = need > tb ? tb / need : 1;
  const iu = add(t, scale(dir, f.ul * k));
  const il = sub(b, scale(dir, f.ll * k));
  const ir = pu.tiedTo(r, fcp(3));
  const itop = pu.tiedTo(t, fcp(1));
  const ibot = pu.tiedTo(b, fcp(2));
  const il_ = pu.tiedTo(l, fcp(23));
  const chain = (apexI, apex, name) => {
    const out = [ir];
    for (const [tt, tag] of [[1 / 3, '1r'], [2 / 3, '2r']]) out.push(pu.push(curve(r, apex, tt, eu, ev), `${name}${tag}`));
    out.push(apexI ?? pu.push(apex, `${name}c`));
    for (const [tt, tag] of [[2 / 3, '2l'], [1 / 3, '1l']]) out.push(pu.push(curve(l, apex, tt, eu, ev), `${name}${tag}`));
    out.push(il_);
    return out;
  };
  const outerU = chain(itop, t, 'lipU');
  const innerU = chain(null, iu, 'inU');
  const innerL = chain(null, il, 'inL');
  const outerL = chain(ibot, b, 'lipD');
  pu.strip(outerU, innerU, Region.UpperLip);
  pu.strip(innerU, innerL, Region.MouthInside);
  pu.strip(innerL, outerL, Region.LowerLip);
  if (pu.record) pu.polys.push([...outerU, ...outerL.slice().reverse().slice(1, outerL.length - 1)]);

  SIDES.forEach((s, si) => {
    const ei = n[s.inner], eo = n[s.outer], up = c[s.upper], lo = c[s.lower];
    eu = unitOr(sub(eo, ei), [1, 0]);
    ev = perpDown(eu);
    const tag = s.tag;
    const a0 = pu.push(ei, `eyeIn${tag}`);
    const a1 = pu.push(curve(ei, up, 0.5, eu, ev), `lidU1${tag}`);
    const a2 = pu.tiedTo(up, s.upper);
    const a3 = pu.push(curve(eo, up, 0.5, eu, ev), `lidU2${tag}`);
    const a4 = pu.push(eo, `eyeOut${tag}`);
    const b1 = pu.push(curve(ei, lo, 0.5, eu, ev), `lidD1${tag}`);
    const b2 = pu.tiedTo(lo, s.lower);
    const b3 = pu.push(curve(eo, lo, 0.5, eu, ev), `lidD2${tag}`);
    pu.strip([a0, a1, a2, a3, a4], [a0, b1, b2, b3, a4], Region.EyeWhite);
    if (pu.record) pu.polys.push([a0, a1, a2, a3, a4, b3, b2, b1]);

    const bi = c[s.browIn], bo = c[s.browOut];
    const bl = len(sub(bo, bi));
    const beu = unitOr(sub(bo, bi), [1, 0]);
    const bev = perpDown(beu);
    const th = f.browThick[si];
    const mid = (tt) => sub(lerp(bi, bo, tt), scale(bev, f.browArch * bl * 4 * tt * (1 - tt)));
    const taper = (tt) => Math.min(3 * Math.min(tt, 1 - tt), 1);
    const i0 = pu.tiedTo(bi, s.browIn);
    const i4 = pu.tiedTo(bo, s.browOut);
    const top = [i0];
    const bot = [i0];
    [0.25, 0.5, 0.75].forEach((tt, kk) => {
      top.push(pu.push(sub(mid(tt), scale(bev, th * 0.45 * taper(tt))), `browU${kk + 1}${tag}`));
      bot.push(pu.push(add(mid(tt), scale(bev, th * 0.55 * taper(tt))), `browD${kk + 1}${tag}`));
    });
    top.push(i4);
    bot.push(i4);
    pu.strip(top, bot, Region.Brow);
    if (pu.record) pu.polys.push([...top, ...bot.slice().reverse().slice(1, bot.length - 1)]);
  });

  const tip = c[fcp(22)];
  const nb = pu.push(n[fcp(21)], 'fcp21');
  const wr = pu.push(add(tip, f.wings[0]), 'wingR');
  const nt = pu.tiedTo(tip, fcp(22));
  const wl = pu.push(add(tip, f.wings[1]), 'wingL');
  if (pu.record) {
    pu.tris.push([[nb, wr, nt], Region.Nose], [[nb, nt, wl], Region.Nose]);
    pu.polys.push([nb, wr, nt, wl]);
  }
}

const ringMargin = (w, h) => Math.max(0.04 * Math.min(w, h), 6);
const clamp = (v, lo, hi) => Math.min(Math.max(v, lo), hi);
const segDist = (p, a, b) => {
  const ab = sub(b, a);
  const t = clamp(dot(sub(p, a), ab) / Math.max(dot(ab, ab), 1e-9), 0, 1);
  return len(sub(p, add(a, scale(ab, t))));
};

function openNeutral(n, iod, ey) {
  const out = n.map((p) => [p[0], p[1]]);
  for (const [up, lo, gap] of [[fcp(6), fcp(7), 0.03], [fcp(24), fcp(25), 0.03], [fcp(1), fcp(2), 0.06]]) {
    const g = dot(sub(n[lo], n[up]), ey);
    if (g < gap * iod) {
      const push = scale(ey, 0.5 * (gap * iod - g));
      out[up] = sub(n[up], push);
      out[lo] = add(n[lo], push);
      if (up === fcp(1)) {
        out[fcp(4)] = sub(n[fcp(4)], push);
        out[fcp(5)] = add(n[fcp(5)], push);
      }
    }
  }
  return out;
}

function fieldWeights(rules, pts, n, iod, ex, ring, outlineFcps) {
  const ey = perpDown(ex);
  const m0 = lerp(n[fcp(9)], n[fcp(27)], 0.5);
  const local = (p) => [dot(sub(p, m0), ex) / iod, dot(sub(p, m0), ey) / iod];
  const yc = 0.5 * (local(n[fcp(3)])[1] + local(n[fcp(23)])[1]);
  const yb = Math.max(local(n[fcp(2)])[1], yc + 0.02);
  const xc = 0.5 * (Math.abs(local(n[fcp(3)])[0]) + Math.abs(local(n[fcp(23)])[0]));
  const xe = Math.max(0.5 * (Math.abs(local(n[fcp(12)])[0]) + Math.abs(local(n[fcp(20)])[0])), xc + 0.05);
  const ychin = Math.max(local(n[fcp(16)])[1], yb + 0.05);
  const sigma = 0.2 * iod;
  const out = [];
  rules.forEach((rule, i) => {
    if (rule !== FIELD) return;
    const p = pts[i];
    const l = local(p);
    const tv = clamp((l[1] - yc) / (yb - yc), 0, 1);
    const th = clamp((xe - Math.abs(l[0])) / (xe - xc), 0, 1);
    let wj = tv * tv * (3 - 2 * tv) * th;
    const w = new Array(CONTROLS.length).fill(0);
    const onOutline = outlineFcps.includes(i);
    const yh = 0.15 * ychin;
    const hinge = clamp((1.05 * (l[1] - yh)) / (ychin - yh), 0, 1.1);
    const rbf = (only, gain) => {
      CONTROLS.forEach((j, k) => {
        if (!only.length || only.includes(j)) {
          const r = len(sub(p, n[j])) / sigma;
          w[k] = gain * Math.exp(-r * r);
        }
      });
      const s = w.reduce((a, v) => a + v, 0);
      if (s > 1) for (let k = 0; k < w.length; k++) w[k] /= s;
    };
    if (ring.includes(i)) wj = 0.7 * hinge;
    else if (onOutline) {
      wj = Math.max(wj, hinge);
      rbf([fcp(10), fcp(11), fcp(28), fcp(29)], 0.8);
    } else {
      wj = Math.max(wj, hinge * clamp((Math.abs(l[0]) - xc) / 0.3, 0, 1));
      rbf([], 1);
    }
    out.push([i, wj, w]);
  });
  return out;
}

function shadeOf(pts, outline, centre) {
  const r = outline.reduce((m, p) => Math.max(m, len(sub(p, centre))), 1);
  return pts.map((p) => clamp(1 - 0.3 * (len(sub(p, centre)) / r) ** 2, 0.55, 1));
}

/** The face model built from a stream's neutral FCPs and frame size. */
export class FaceModel {
  /**
   * @param n neutral FCPs [[x,y]×29] (the codec header's)
   * @param mirrored the paper's mode: the left half mirrors the right
   */
  constructor(n0, width, height, mirrored = false) {
    if (!(width > 0 && height > 0 && width <= 16384 && height <= 16384)) throw new Error(`bad frame size ${width}x${height}`);
    if (n0.flat().some((v) => !Number.isFinite(v))) throw new Error('first-frame FCPs are degenerate: non-finite coordinate');
    const iod = iodOf(n0);
    if (iod < 8) throw new Error('first-frame FCPs are degenerate: outer eye corners 9 and 27 (nearly) coincide');
    const ex = unitOr(sub(n0[fcp(27)], n0[fcp(9)]), [1, 0]);
    const ey = perpDown(ex);
    const n = openNeutral(n0, iod, ey);
    const ebw = (i, o) => len(sub(n[o], n[i]));
    const features = {
      ul: Math.min(len(sub(n[fcp(4)], n[fcp(1)])), 0.3 * iod),
      ll: Math.min(len(sub(n[fcp(2)], n[fcp(5)])), 0.3 * iod),
      browThick: [0.2 * ebw(fcp(10), fcp(11)), 0.2 * ebw(fcp(28), fcp(29))],
      browArch: 0.08,
      wings: [add(scale(ex, -0.17 * iod), scale(ey, -0.04 * iod)), add(scale(ex, 0.17 * iod), scale(ey, -0.04 * iod))],
      lipGap: LIP_GAP * iod,
    };
    const pu = new Pusher(true);
    layoutFeatures(pu, n, n, features);
    const nFeature = pu.pts.length;
    const rules = new Array(nFeature).fill(FEATURE);
    for (const [i, j] of pu.tied) rules[i] = j;
    pu.labels.forEach((l, i) => {
      if (l.startsWith('eyeIn') || l.startsWith('eyeOut') || l === 'fcp21') rules[i] = RIGID;
    });
    const featurePolys = pu.polys.map((p) => p.map((i) => pu.pts[i]));

    const outline = [];
    for (let id = 12; id <= 20; id++) {
      outline.push(pu.push(n[fcp(id)], `fcp${id}`));
      rules.push(FIELD);
    }
    const cm = lerp(n[fcp(12)], n[fcp(20)], 0.5);
    const a = len(sub(n[fcp(20)], n[fcp(12)])) * 0.5;
    [30, 60, 90, 120, 150].forEach((deg, k) => {
      const th = (deg * Math.PI) / 180;
      outline.push(pu.push(add(cm, add(scale(ex, a * Math.cos(th)), scale(ey, -0.95 * iod * Math.sin(th)))), `head${k + 1}`));
      rules.push(FIELD);
    });
    const featurePts = featurePolys.flat();
    const centre = scale(outline.reduce((s, i) => add(s, pu.pts[i]), [0, 0]), 1 / outline.length);
    const clearance = 0.14 * iod;
    for (let round = 0; round < 3; round++) {
      for (let k = 0; k < outline.length; k++) {
        const prev = outline[(k + outline.length - 1) % outline.length];
        const next = outline[(k + 1) % outline.length];
        const i = outline[k];
        const base = pu.pts[i];
        // f32 steps, as in Rust, so the loop stops at the same share.
        let s = 1;
        while (s < 1.3) {
          const q1 = add(centre, scale(sub(base, centre), Math.fround(s + 0.01)));
          if (q1[0] < 2 || q1[1] < 2 || q1[0] > width - 3 || q1[1] > height - 3) break;
          const q = add(centre, scale(sub(base, centre), s));
          const ok = featurePts.every((f) => segDist(f, pu.pts[prev], q) >= clearance && segDist(f, q, pu.pts[next]) >= clearance);
          if (ok) break;
          s = Math.fround(s + 0.01);
        }
        pu.pts[i] = add(centre, scale(sub(base, centre), s));
      }
    }
    const mo = ringMargin(width, height);
    for (const i of outline) {
      const p = pu.pts[i];
      pu.pts[i] = [clamp(p[0], mo, width - 1 - mo), clamp(p[1], mo, height - 1 - mo)];
    }
    const outlinePoly = outline.map((i) => pu.pts[i]);

    const m0 = lerp(n[fcp(9)], n[fcp(27)], 0.5);
    const h = (x, y) => add(m0, add(scale(ex, x * iod), scale(ey, y * iod)));
    const cands = [[h(0, -0.27), 'glabella']];
    for (const [sx, tag] of [[-1, 'r'], [1, 'l']]) {
      for (const [x, y, name] of [
        [0.3, -0.45, 'forehead'], [0.62, -0.3, 'temple'], [0.35, 0.2, 'undereye'], [0.62, 0.42, 'cheek'],
        [0.17, 0.16, 'noseside'], [0.38, 0.56, 'nasolabial'], [0.28, 1.05, 'chinside'], [0.62, 0.82, 'jawcheek'],
        [0.12, 0.58, 'philtrum'],
      ]) cands.push([h(sx * x, y), `${name}${tag}`]);
    }
    cands.push([h(0, -0.55), 'forehead'], [h(0, 1.1), 'chin']);
    const minGap = 0.06 * iod;
    for (const [p, name] of cands) {
      const edgesClear = [...featurePolys, outlinePoly].every((poly) =>
        poly.every((_, k) => segDist(p, poly[k], poly[(k + 1) % poly.length]) >= minGap));
      const free = insidePolygon(p, outlinePoly) && !featurePolys.some((poly) => insidePolygon(p, poly))
        && edgesClear && pu.pts.every((q) => len(sub(p, q)) >= minGap);
      if (free) {
        pu.push(p, name);
        rules.push(FIELD);
      }
    }

    const centroid = scale(outlinePoly.reduce((s, p) => add(s, p), [0, 0]), 1 / outlinePoly.length);
    const wf = width, hf = height;
    const margin = ringMargin(width, height);
    const ring = [];
    outlinePoly.forEach((p, k) => {
      const d = sub(p, centroid);
      let s = Math.fround(1.3);
      while (s > 1) {
        const q = add(centroid, scale(d, s));
        if (q[0] >= margin && q[1] >= margin && q[0] <= wf - 1 - margin && q[1] <= hf - 1 - margin) break;
        s = Math.fround(s - Math.fround(0.02));
      }
      const q = add(centroid, scale(d, s));
      const edge = Math.min(q[0], q[1], wf - 1 - q[0], hf - 1 - q[1]);
      if (s >= Math.fround(1.08) && edge >= 2 * margin && pu.pts.every((o) => len(sub(q, o)) >= minGap)) {
        ring.push([pu.push(q, `ring${k + 1}`), outline[k]]);
        rules.push(FIELD);
      }
    });
    const border = [];
    const corners = [[-3, -3], [wf + 2, -3], [wf + 2, hf + 2], [-3, hf + 2]];
    for (let k = 0; k < 4; k++) {
      const ca = corners[k], cb = corners[(k + 1) % 4];
      const out = perpDown(unitOr(sub(cb, ca), [1, 0]));
      const outward = unitOr([cb[1] - ca[1], ca[0] - cb[0]], out);
      border.push(ca);
      for (const t of [0.25, 0.5, 0.75]) border.push(add(lerp(ca, cb, t), scale(outward, 6 * Math.sin(Math.PI * t))));
    }
    border.forEach((p, k) => {
      pu.push(p, `frame${k + 1}`);
      rules.push(FIXED);
    });
    const pts = pu.pts.slice();

    const innerLip = new Set();
    for (let i = 0; i < nFeature; i++) if (pu.labels[i].startsWith('inU') || pu.labels[i].startsWith('inL')) innerLip.add(i);
    const used = [];
    for (let i = 0; i < pts.length; i++) if (!innerLip.has(i)) used.push(i);
    const subPts = used.map((i) => pts[i]);
    const localIdx = new Map(used.map((g, k) => [g, k]));
    const lc = (g) => localIdx.get(g) ?? 0;
    const tris = delaunay(subPts);
    const constraints = [];
    for (const poly of [...pu.polys, outline]) {
      for (let k = 0; k < poly.length; k++) constraints.push([lc(poly[k]), lc(poly[(k + 1) % poly.length])]);
    }
    enforceEdges(subPts, tris, constraints);
    const triangles = [];
    for (const t of tris) {
      const g = t.map((i) => used[i]);
      const c = scale(add(add(pts[g[0]], pts[g[1]]), pts[g[2]]), 1 / 3);
      if (featurePolys.some((poly) => insidePolygon(c, poly))) continue;
      triangles.push([g, insidePolygon(c, outlinePoly) ? Region.Skin : Region.Background]);
    }
    triangles.push(...pu.tris);
    const total = triangles.reduce((s, [t]) => s + Math.abs(cross3(pts[t[0]], pts[t[1]], pts[t[2]])) * 0.5, 0);
    const want = polygonArea(border);
    if (Math.abs(total - want) > 1e-3 * want) throw new Error('feature outlines overlap (the mesh does not tile the frame)');

    this.mirrored = mirrored;
    this.neutralFcp = n;
    this.width = width;
    this.height = height;
    this.features = features;
    this.rules = rules;
    this.labels = pu.labels.slice(0, pts.length);
    this.regions = triangles.map(([, r]) => r);
    this.shade = shadeOf(pts, outlinePoly, centroid);
    this.ex = ex;
    this.iod = iod;
    this.irisNeutral = [0, 1].map((si) => {
      const s = SIDES[si];
      const ei = n[s.inner], eo = n[s.outer];
      const ev = perpDown(unitOr(sub(eo, ei), [1, 0]));
      const midp = lerp(ei, eo, 0.5);
      const lidMid = lerp(n[s.upper], n[s.lower], 0.5);
      return { centre: add(midp, scale(ev, dot(sub(lidMid, midp), ev))), radius: len(sub(eo, ei)) * 0.25 };
    });
    const ringIds = ring.map((r) => r[0]);
    this.motion = {
      neutral: pts, field: fieldWeights(rules, pts, n, iod, ex, ringIds, outline.slice(0, 9)),
      nFeature, ring, outline, drivers: [], neighbours: [],
    };
    this.triangles = [];
    this.motion.drivers = this.driversOf();
    const open = n.map((p) => [p[0], p[1]]);
    open[fcp(2)] = add(open[fcp(2)], scale(ey, 0.3 * iod));
    const openPose = this.place(open);
    this.triangles = triangles.map(([t]) => {
      let ar = cross3(pts[t[0]], pts[t[1]], pts[t[2]]);
      if (Math.abs(ar) < 0.5) ar = cross3(openPose[t[0]], openPose[t[1]], openPose[t[2]]);
      return ar < 0 ? [t[0], t[2], t[1]] : [t[0], t[1], t[2]];
    });
    const nb = pts.map(() => []);
    for (const t of this.triangles) {
      for (let k = 0; k < 3; k++) {
        for (const d of [1, 2]) {
          const x = t[k], y = t[(k + d) % 3];
          if (!nb[x].includes(y)) nb[x].push(y);
        }
      }
    }
    this.motion.neighbours = nb;
    const neutralMesh = this.poseUncorrected(n);
    if (this.folded(neutralMesh.vertices)) throw new Error('the neutral mesh has a zero-area or folded triangle');
    this.neutralMesh = neutralMesh;
  }

  driversOf() {
    const bits = (ids) => ids.reduce((m, j) => m | (1 << j), 0);
    const out = this.rules.map((rule, i) => {
      if (rule >= 0) return 1 << rule;
      if (rule !== FEATURE) return 0;
      const label = this.labels[i];
      const side = label.endsWith('l') ? SIDES[1] : SIDES[0];
      if (['lipU', 'inU', 'inL', 'lipD'].some((p) => label.startsWith(p))) return bits([fcp(1), fcp(2), fcp(3), fcp(23)]);
      if (label.startsWith('lid')) return bits([side.upper, side.lower]);
      if (label.startsWith('brow')) return bits([side.browIn, side.browOut]);
      return bits([fcp(22)]);
    });
    for (const [v, wj, w] of this.motion.field) {
      let m = wj > 0.01 ? 1 << fcp(2) : 0;
      w.forEach((wk, k) => {
        if (wk * (1 - wj) > 0.01) m |= 1 << CONTROLS[k];
      });
      out[v] |= m;
    }
    for (const [i, o] of this.motion.ring) out[i] |= out[o];
    return out;
  }

  /** Rigid head motion from the first frame to `q` (lower-lid line, nose tip). */
  headMotion(q) {
    const n = this.neutralFcp;
    const v0 = sub(n[fcp(25)], n[fcp(7)]);
    const v1 = sub(q[fcp(25)], q[fcp(7)]);
    const d = dot(v0, v0);
    let z = [(v1[0] * v0[0] + v1[1] * v0[1]) / d, (v1[1] * v0[0] - v1[0] * v0[1]) / d];
    const s = len(z);
    if (!Number.isFinite(s) || d < 1e-6) z = [1, 0];
    else if (!(s >= 0.25 && s <= 4)) z = scale(z, clamp(s, 0.25, 4) / s);
    const lid0 = lerp(n[fcp(7)], n[fcp(25)], 0.5);
    const lid1 = lerp(q[fcp(7)], q[fcp(25)], 0.5);
    const byLids = new Similarity(lid0, lid1, z);
    const predicted = byLids.apply(n[fcp(22)]);
    const r = sub(q[fcp(22)], predicted);
    const tol = 0.08 * iodOf(n) * len(z);
    const wn = Math.exp(-(dot(r, r) / Math.max(tol * tol, 1e-6)));
    const target = add(predicted, scale(r, wn));
    if (target.some((v) => !Number.isFinite(v))) return Similarity.identity(n[fcp(22)]);
    return new Similarity(n[fcp(22)], target, z);
  }

  place(q) {
    const sim = this.headMotion(q);
    return this.placeControls(this.controls(q, sim), sim);
  }

  controls(q, sim) {
    const n = this.neutralFcp;
    const c = q.map((p) => sim.invert(p));
    if (this.mirrored) {
      for (const [r, l] of [[3, 23], [6, 24], [7, 25], [10, 28], [11, 29]]) {
        const d = sub(c[fcp(r)], n[fcp(r)]);
        c[fcp(l)] = add(n[fcp(l)], sub(d, scale(this.ex, 2 * dot(d, this.ex))));
      }
    }
    return c;
  }

  placeControls(c, sim) {
    const n = this.neutralFcp;
    const pu = new Pusher(false);
    layoutFeatures(pu, c, n, this.features);
    const m = this.motion;
    const head = pu.pts;
    for (let i = m.nFeature; i < m.neutral.length; i++) head.push(m.neutral[i]);
    const disp = CONTROLS.map((j) => sub(c[j], n[j]));
    const jaw = sub(c[fcp(2)], n[fcp(2)]);
    for (const [v, wj, w] of m.field) {
      let d = [0, 0];
      for (let k = 0; k < w.length; k++) d = add(d, scale(disp[k], w[k]));
      d = add(scale(jaw, wj), scale(d, 1 - wj));
      head[v] = add(head[v], d);
    }
    const out = head.map((p, i) => (this.rules[i] !== FIXED ? sim.apply(p) : p));
    const mm = 0.5 * ringMargin(this.width, this.height);
    const xmax = this.width - 1 - mm, ymax = this.height - 1 - mm;
    const [zr, zi] = sim.z;
    const mo = 2 * mm;
    const oxmax = this.width - 1 - mo, oymax = this.height - 1 - mo;
    for (const o of m.outline) out[o] = [clamp(out[o][0], mo, Math.max(oxmax, mo)), clamp(out[o][1], mo, Math.max(oymax, mo))];
    for (const [i, oi] of m.ring) {
      const d0 = sub(m.neutral[i], m.neutral[oi]);
      const d = [zr * d0[0] - zi * d0[1], zi * d0[0] + zr * d0[1]];
      const o = out[oi];
      let t = 1;
      for (const [ci, hi] of [[0, Math.max(xmax, mm)], [1, Math.max(ymax, mm)]]) {
        if (o[ci] + d[ci] > hi && d[ci] > 0) t = Math.min(t, (hi - o[ci]) / d[ci]);
        if (o[ci] + d[ci] < mm && d[ci] < 0) t = Math.min(t, (mm - o[ci]) / d[ci]);
      }
      const p = add(o, scale(d, Math.max(t, 0)));
      out[i] = [clamp(p[0], mm, Math.max(xmax, mm)), clamp(p[1], mm, Math.max(ymax, mm))];
    }
    return out;
  }

  irisesFor(sim) {
    return this.irisNeutral.map((i) => ({ centre: sim.apply(i.centre), radius: i.radius * sim.scale() }));
  }

  /** Poses the model for one frame's FCPs; never folded (crates/receiver `pose`). */
  pose(q) {
    const sim = this.headMotion(q);
    const irises = this.irisesFor(sim);
    const mesh = (vertices) => ({ vertices, irises });
    const none = new Array(29).fill(false);
    const c = this.controls(q, sim);
    const exact = this.tie(this.placeControls(c, sim), q, none);
    if (!this.folded(exact)) return mesh(exact);
    const untangled = exact.map((p) => [p[0], p[1]]);
    if (this.untangle(untangled)) return mesh(untangled);
    const [cs, moved] = this.sanitise(c);
    const fixed = this.tie(this.placeControls(cs, sim), q, moved);
    if (!this.folded(fixed)) return mesh(fixed);
    const n = this.neutralFcp;
    let mask = 0;
    let current = fixed;
    for (let round = 0; round < LOCAL_ROUNDS; round++) {
      const grown = mask | this.driversOfFolds(current);
      if (grown === mask) break;
      mask = grown;
      const tied = moved.map((t, j) => t || (mask & (1 << j)) !== 0);
      const m = mask;
      const blend = (t) => {
        const b = cs.map((bi, j) => ((m & (1 << j)) !== 0 ? lerp(n[j], bi, t) : bi));
        return this.tie(this.placeControls(b, sim), q, tied);
      };
      const base = blend(0);
      if (this.folded(base)) {
        current = base;
        continue;
      }
      return mesh(this.largestFoldFree(base, blend));
    }
    const blend = (t) => this.placeControls(n.map((bi, j) => lerp(bi, cs[j], t)), sim);
    const base = blend(0);
    if (this.folded(base)) return { vertices: this.neutralMesh.vertices, irises: this.irisNeutral };
    return mesh(this.largestFoldFree(base, blend));
  }

  poseUncorrected(q) {
    const sim = this.headMotion(q);
    return { vertices: this.tie(this.placeControls(this.controls(q, sim), sim), q, new Array(29).fill(false)), irises: this.irisesFor(sim) };
  }

  tie(vertices, q, moved) {
    const left = [fcp(23), fcp(24), fcp(25), fcp(28), fcp(29)];
    this.rules.forEach((j, i) => {
      if (j >= 0 && !moved[j] && (!this.mirrored || !left.includes(j))) vertices[i] = [q[j][0], q[j][1]];
    });
    return vertices;
  }

  untangle(v) {
    const min = MIN_AREA2 * this.iod * this.iod;
    const nb = this.motion.neighbours;
    const movable = new Array(v.length).fill(false);
    for (let round = 0; round < UNTANGLE_ROUNDS; round++) {
      movable.fill(false);
      let any = false;
      for (const [a, b, c] of this.triangles) {
        const area = cross3(v[a], v[b], v[c]);
        if (Number.isNaN(area) || area <= min) {
          any = true;
          for (const i of [a, b, c]) movable[i] ||= this.rules[i] === FIELD;
        }
      }
      if (!any) return true;
      if (round >= UNTANGLE_ROUNDS / 2) {
        const seeds = [];
        for (let i = 0; i < v.length; i++) if (movable[i]) seeds.push(i);
        for (const i of seeds) for (const j of nb[i]) movable[j] ||= this.rules[j] === FIELD;
      }
      const old = v.map((p) => p);
      let moved = false;
      for (let i = 0; i < v.length; i++) {
        if (movable[i] && nb[i].length) {
          const s = nb[i].reduce((acc, j) => add(acc, old[j]), [0, 0]);
          v[i] = scale(s, 1 / nb[i].length);
          moved = true;
        }
      }
      if (!moved) return false;
    }
    return !this.folded(v);
  }

  driversOfFolds(v) {
    const min = MIN_AREA2 * this.iod * this.iod;
    const d = this.motion.drivers;
    let m = 0;
    for (const [a, b, c] of this.triangles) {
      const area = cross3(v[a], v[b], v[c]);
      if (Number.isNaN(area) || area <= min) m |= d[a] | d[b] | d[c];
    }
    return m;
  }

  largestFoldFree(base, blend) {
    let lo = 0, hi = 1, best = base;
    for (let k = 0; k < BISECTION_STEPS; k++) {
      const t = 0.5 * (lo + hi);
      const v = blend(t);
      if (this.folded(v)) hi = t;
      else {
        lo = t;
        best = v;
      }
    }
    return best;
  }

  folded(v) {
    const min = MIN_AREA2 * this.iod * this.iod;
    return this.triangles.some(([a, b, c]) => {
      const ar = cross3(v[a], v[b], v[c]);
      return Number.isNaN(ar) || ar <= min;
    });
  }

  /** Moves implausible head-frame controls into a plausible face (crates/receiver `sanitise`). */
  sanitise(c) {
    const n = this.neutralFcp, d = this.iod;
    const ex = this.ex, ey = perpDown(this.ex);
    const to = (p) => [dot(p, ex), dot(p, ey)];
    const l = c.map(to);
    const ln = n.map(to);
    const orig = l.map((p) => [p[0], p[1]]);
    l.forEach((p, j) => {
      const r = (j === fcp(2) ? 1 : 0.8) * d;
      const off = sub(p, ln[j]);
      const k = len(off);
      if (Number.isNaN(k) || k > r) l[j] = Number.isFinite(k) ? add(ln[j], scale(off, r / k)) : [ln[j][0], ln[j][1]];
    });
    const order = (a, b, gap) => (b - a < gap ? [0.5 * (a + b) - 0.5 * gap, 0.5 * (a + b) + 0.5 * gap] : [a, b]);
    const xa = Math.min(ln[fcp(26)][0], ln[fcp(8)][0]), xb = Math.max(ln[fcp(26)][0], ln[fcp(8)][0]);
    l[fcp(22)][0] = clamp(l[fcp(22)][0], xa, xb);
    const mw = Math.abs(ln[fcp(23)][0] - ln[fcp(3)][0]);
    const [xr, xl] = order(l[fcp(3)][0], l[fcp(23)][0], 0.4 * mw);
    l[fcp(3)][0] = xr;
    l[fcp(23)][0] = xl;
    const w = xl - xr;
    for (const j of [fcp(1), fcp(2)]) l[j][0] = clamp(l[j][0], xr + 0.25 * w, xl - 0.25 * w);
    l[fcp(1)][1] = Math.max(l[fcp(1)][1], l[fcp(22)][1] + 0.08 * d);
    [l[fcp(1)][1], l[fcp(2)][1]] = order(l[fcp(1)][1], l[fcp(2)][1], 0.02 * d);
    for (const s of SIDES) {
      const ci = ln[s.inner], co = ln[s.outer];
      const lo = Math.min(ci[0], co[0]), hi = Math.max(ci[0], co[0]);
      const qq = 0.25 * (hi - lo);
      for (const j of [s.upper, s.lower]) l[j][0] = clamp(l[j][0], lo + qq, hi - qq);
      const [yu, yl] = order(l[s.upper][1], l[s.lower][1], 0.005 * d);
      l[s.upper][1] = yu;
      l[s.lower][1] = yl;
      const top = Math.min(yu, ci[1], co[1]) - 0.08 * d;
      for (const j of [s.browIn, s.browOut]) l[j][1] = Math.min(l[j][1], top);
      const sign = ln[s.browOut][0] >= ln[s.browIn][0] ? 1 : -1;
      const span = 0.5 * Math.abs(ln[s.browOut][0] - ln[s.browIn][0]);
      const [a, b] = order(sign * l[s.browIn][0], sign * l[s.browOut][0], span);
      l[s.browIn][0] = sign * a;
      l[s.browOut][0] = sign * b;
    }
    const out = c.map((p) => [p[0], p[1]]);
    const moved = new Array(29).fill(false);
    for (let j = 0; j < 29; j++) {
      if (l[j][0] !== orig[j][0] || l[j][1] !== orig[j][1]) {
        moved[j] = true;
        out[j] = add(scale(ex, l[j][0]), scale(ey, l[j][1]));
      }
    }
    return [out, moved];
  }
}
