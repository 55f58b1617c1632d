// Bowyer–Watson Delaunay and edge forcing of crates/receiver/src/triangulate.rs
// (same order of operations, so the same triangles).

const orient = (p, a, b, c) => (p[b][0] - p[a][0]) * (p[c][1] - p[a][1]) - (p[b][1] - p[a][1]) * (p[c][0] - p[a][0]);

function inCircumcircle(p, t, q) {
  const [a, b, c] = t;
  const ax = p[a][0] - q[0], ay = p[a][1] - q[1];
  const bx = p[b][0] - q[0], by = p[b][1] - q[1];
  const cx = p[c][0] - q[0], cy = p[c][1] - q[1];
  const det = (ax * ax + ay * ay) * (bx * cy - cx * by) - (bx * bx + by * by) * (ax * cy - cx * ay)
    + (cx * cx + cy * cy) * (ax * by - bx * ay);
  return orient(p, a, b, c) > 0 ? det > 0 : det < 0;
}

/** Delaunay triangulation of `points` (index triples). */
export function delaunay(points) {
  const n = points.length;
  if (n < 3) throw new Error('too few points to triangulate');
  const p = points.map((q) => [q[0], q[1]]);
  const lo = [Infinity, Infinity];
  const hi = [-Infinity, -Infinity];
  for (const q of p) for (let k = 0; k < 2; k++) { lo[k] = Math.min(lo[k], q[k]); hi[k] = Math.max(hi[k], q[k]); }
  const span = Math.max(hi[0] - lo[0], hi[1] - lo[1], 1) * 20;
  const mid = [(lo[0] + hi[0]) * 0.5, (lo[1] + hi[1]) * 0.5];
  p.push([mid[0] - span, mid[1] - span], [mid[0] + span, mid[1] - span], [mid[0], mid[1] + span]);
  let tris = [[n, n + 1, n + 2]];
  for (let i = 0; i < n; i++) {
    const q = p[i];
    const bad = [];
    const keep = [];
    for (const t of tris) (inCircumcircle(p, t, q) ? bad : keep).push(t);
    const edges = [];
    for (const t of bad) {
      for (let k = 0; k < 3; k++) {
        const e0 = t[k], e1 = t[(k + 1) % 3];
        const pos = edges.findIndex(([a, b]) => (a === e1 && b === e0) || (a === e0 && b === e1));
        if (pos >= 0) {
          // swap_remove, as in Rust: the order of the cavity edges matters for the result's order
          edges[pos] = edges[edges.length - 1];
          edges.pop();
        } else edges.push([e0, e1]);
      }
    }
    tris = keep;
    for (const [a, b] of edges) tris.push([a, b, i]);
  }
  tris = tris.filter((t) => t.every((v) => v < n)).filter((t) => Math.abs(orient(p, t[0], t[1], t[2])) > 1e-9);
  if (!tris.length) throw new Error('too few points to triangulate');
  return tris;
}

const hasEdge = (tris, a, b) => tris.some((t) => t.includes(a) && t.includes(b));

function crosses(p, a, b, c, d) {
  if (a === c || a === d || b === c || b === d) return false;
  return orient(p, a, b, c) * orient(p, a, b, d) < 0 && orient(p, c, d, a) * orient(p, c, d, b) < 0;
}

/** Forces each constraint edge in by flipping the edges that cross it. */
export function enforceEdges(points, tris, constraints) {
  const p = points;
  for (const [a, b] of constraints) {
    let guard = 0;
    while (!hasEdge(tris, a, b)) {
      if (++guard > 10000) throw new Error(`cannot insert outline edge ${a}-${b}`);
      let flipped = false;
      search: for (let i = 0; i < tris.length; i++) {
        for (let k = 0; k < 3; k++) {
          const c = tris[i][k], d = tris[i][(k + 1) % 3], e = tris[i][(k + 2) % 3];
          if (!crosses(p, a, b, c, d)) continue;
          const j = tris.findIndex((t, jj) => jj !== i && t.includes(c) && t.includes(d));
          if (j < 0) continue;
          const f = tris[j].find((v) => v !== c && v !== d);
          if (f === undefined) continue;
          if (!crosses(p, c, d, e, f)) continue;
          tris[i] = [e, f, c];
          tris[j] = [f, e, d];
          flipped = true;
          break search;
        }
      }
      if (!flipped) throw new Error(`cannot insert outline edge ${a}-${b}`);
    }
  }
}
