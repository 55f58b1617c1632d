//! Fold repair: skin untangling and the blends toward the neutral face that
//! keep every posed triangle positively oriented, and the plausibility rules
//! of [`FaceModel::sanitise`].

use super::topology::perp_down;
use super::*;

/// Least doubled signed area of a posed triangle, in IOD²: far above f32
/// rounding at frame coordinates, far below any triangle a face shows.
pub const MIN_AREA2: f32 = 1e-5;

/// Least gap between the inner lip contours, in IOD.
pub(super) const LIP_GAP: f32 = 0.004;

/// Rounds of skin untangling before any tracked point is moved.
pub(super) const UNTANGLE_ROUNDS: usize = 8;

/// Rounds of widening the set of FCPs blended locally before the whole
/// face is blended.
pub(super) const LOCAL_ROUNDS: usize = 3;

/// Bisection steps of the blend towards the neutral face (share to 1/256).
pub(super) const BISECTION_STEPS: usize = 8;

impl FaceModel {
    /// Moves the free (skin, outline, head-ring) vertices of folded triangles
    /// towards the mean of their neighbours, a few rounds, widening to their
    /// free neighbours after half of them: a fold that is only skin lagging
    /// behind a feature is undone without moving any tracked point. Returns
    /// whether the result is fold-free.
    pub(super) fn untangle(&self, v: &mut [Point]) -> bool {
        let min = MIN_AREA2 * self.iod * self.iod;
        let rules = &self.topology.rules;
        let nb = &self.motion.neighbours;
        let mut movable = vec![false; v.len()];
        for round in 0..UNTANGLE_ROUNDS {
            movable.iter_mut().for_each(|m| *m = false);
            let mut any = false;
            for t in &self.topology.triangles {
                let [a, b, c] = t.map(usize::from);
                let area = cross3(v[a], v[b], v[c]);
                if area.is_nan() || area <= min {
                    any = true;
                    for i in [a, b, c] {
                        movable[i] |= rules[i] == VertexRule::Field;
                    }
                }
            }
            if !any {
                return true;
            }
            if round >= UNTANGLE_ROUNDS / 2 {
                let seeds: Vec<usize> = (0..v.len()).filter(|&i| movable[i]).collect();
                for i in seeds {
                    for &j in &nb[i] {
                        movable[usize::from(j)] |= rules[usize::from(j)] == VertexRule::Field;
                    }
                }
            }
            let old = v.to_vec();
            let mut moved = false;
            for (i, p) in v.iter_mut().enumerate() {
                if movable[i] && !nb[i].is_empty() {
                    let s = nb[i].iter().fold([0.0f32; 2], |s, &j| add(s, old[usize::from(j)]));
                    *p = scale(s, 1.0 / nb[i].len() as f32);
                    moved = true;
                }
            }
            if !moved {
                return false;
            }
        }
        !self.folded(v)
    }

    /// The drivers (bit mask over FCP indices) of every folded triangle.
    pub(super) fn drivers_of_folds(&self, v: &[Point]) -> u32 {
        let min = MIN_AREA2 * self.iod * self.iod;
        let d = &self.motion.drivers;
        let mut m = 0;
        for t in &self.topology.triangles {
            let [a, b, c] = t.map(usize::from);
            let area = cross3(v[a], v[b], v[c]);
            if area.is_nan() || area <= min {
                m |= d[a] | d[b] | d[c];
            }
        }
        m
    }

    /// Bisects the blend share `t` in 0..1 (`blend(0)` = `base`, known not to
    /// fold) for the largest share whose mesh does not fold; returns it and its mesh.
    pub(super) fn largest_fold_free(
        &self,
        base: Vec<Point>,
        blend: impl Fn(f32) -> Vec<Point>,
    ) -> (f32, Vec<Point>) {
        let (mut lo, mut hi, mut best) = (0.0f32, 1.0f32, base);
        for _ in 0..BISECTION_STEPS {
            let t = 0.5 * (lo + hi);
            let v = blend(t);
            if self.folded(&v) {
                hi = t;
            } else {
                lo = t;
                best = v;
            }
        }
        (lo, best)
    }

    /// True if some triangle is turned over, (nearly) zero-area or not finite.
    pub(super) fn folded(&self, v: &[Point]) -> bool {
        let min = MIN_AREA2 * self.iod * self.iod;
        self.topology.triangles.iter().any(|t| {
            let a = cross3(v[usize::from(t[0])], v[usize::from(t[1])], v[usize::from(t[2])]);
            a.is_nan() || a <= min
        })
    }

    /// Moves head-frame controls `c` into a plausible face (IOD units, head
    /// axes: x from the subject's right to left eye, y down); returns the
    /// result and which points it moved. The rules, in order:
    /// every point within 0.8 IOD of neutral (the chin point 2 within 1.0);
    /// the nose tip between the inner eye corners and above the upper lip;
    /// mouth corners at least 0.4·MW apart and in order, lip mid-points in the
    /// middle half between them, lower lip at least 0.02 below the upper;
    /// each lid in the middle half of its eye, the lower lid at least 0.005
    /// below the upper; brow ends in order, at least half their neutral
    /// length apart and 0.08 above the eye.
    pub fn sanitise(&self, c: &FcpSet) -> (FcpSet, [bool; fap::NUM_FCP]) {
        let (n, d) = (&self.neutral_fcp, self.iod);
        let (ex, ey) = (self.ex, perp_down(self.ex));
        let to = |p: Point| [dot(p, ex), dot(p, ey)];
        let mut l: Vec<Point> = c.iter().map(|&p| to(p)).collect();
        let ln: Vec<Point> = n.iter().map(|&p| to(p)).collect();
        let orig = l.clone();

        for (j, (p, q)) in l.iter_mut().zip(&ln).enumerate() {
            let r = if j == fcp(2) { 1.0 } else { 0.8 } * d;
            let off = sub(*p, *q);
            let k = len(off);
            if k.is_nan() || k > r {
                *p = if k.is_finite() { add(*q, scale(off, r / k)) } else { *q };
            }
        }
        // Two values kept at least `gap` apart in order (a below b), moved
        // symmetrically about their middle when they are not.
        let order = |a: &mut f32, b: &mut f32, gap: f32| {
            if *b - *a < gap {
                let m = 0.5 * (*a + *b);
                *a = m - 0.5 * gap;
                *b = m + 0.5 * gap;
            }
        };
        let (xa, xb) = (ln[fcp(26)][0].min(ln[fcp(8)][0]), ln[fcp(26)][0].max(ln[fcp(8)][0]));
        l[fcp(22)][0] = l[fcp(22)][0].clamp(xa, xb);

        // Mouth.
        let mw = (ln[fcp(23)][0] - ln[fcp(3)][0]).abs();
        let (mut xr, mut xl) = (l[fcp(3)][0], l[fcp(23)][0]);
        order(&mut xr, &mut xl, 0.4 * mw);
        (l[fcp(3)][0], l[fcp(23)][0]) = (xr, xl);
        let w = xl - xr;
        for j in [fcp(1), fcp(2)] {
            l[j][0] = l[j][0].clamp(xr + 0.25 * w, xl - 0.25 * w);
        }
        l[fcp(1)][1] = l[fcp(1)][1].max(l[fcp(22)][1] + 0.08 * d);
        let (mut yt, mut yb) = (l[fcp(1)][1], l[fcp(2)][1]);
        order(&mut yt, &mut yb, 0.02 * d);
        (l[fcp(1)][1], l[fcp(2)][1]) = (yt, yb);

        for s in &SIDES {
            let (ci, co) = (ln[s.inner], ln[s.outer]);
            let (lo, hi) = (ci[0].min(co[0]), ci[0].max(co[0]));
            let q = 0.25 * (hi - lo);
            for j in [s.upper, s.lower] {
                l[j][0] = l[j][0].clamp(lo + q, hi - q);
            }
            let (mut yu, mut yl) = (l[s.upper][1], l[s.lower][1]);
            order(&mut yu, &mut yl, 0.005 * d);
            (l[s.upper][1], l[s.lower][1]) = (yu, yl);
            let top = yu.min(ci[1]).min(co[1]) - 0.08 * d;
            for j in [s.brow_in, s.brow_out] {
                l[j][1] = l[j][1].min(top);
            }
            // Brow ends in their neutral order along x.
            let sign = if ln[s.brow_out][0] >= ln[s.brow_in][0] { 1.0 } else { -1.0 };
            let span = 0.5 * (ln[s.brow_out][0] - ln[s.brow_in][0]).abs();
            let (mut a, mut b) = (sign * l[s.brow_in][0], sign * l[s.brow_out][0]);
            order(&mut a, &mut b, span);
            (l[s.brow_in][0], l[s.brow_out][0]) = (sign * a, sign * b);
        }

        let mut out = *c;
        let mut moved = [false; fap::NUM_FCP];
        for j in 0..fap::NUM_FCP {
            if l[j] != orig[j] {
                moved[j] = true;
                out[j] = add(scale(ex, l[j][0]), scale(ey, l[j][1]));
            }
        }
        (out, moved)
    }
}
