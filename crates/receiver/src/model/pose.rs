//! Posing: rigid head motion, the feature rules in the head frame, the
//! skin field, and the tracked vertices tied to their FCPs.

use super::fold::LOCAL_ROUNDS;
use super::topology::{Pusher, layout_features};
use super::*;

impl FaceModel {
    /// Rigid head motion from the first frame to `q`: rotation and scale of
    /// the lower-eyelid line (lower lids move least in blinks and winks),
    /// translation of the nose tip unless a head turn makes it run away from
    /// the eyes. Clamped so bad input cannot blow it up.
    pub fn head_motion(&self, q: &FcpSet) -> Similarity {
        let n = &self.neutral_fcp;
        let v0 = sub(n[fcp(25)], n[fcp(7)]);
        let v1 = sub(q[fcp(25)], q[fcp(7)]);
        let d = dot(v0, v0);
        let mut z = [(v1[0] * v0[0] + v1[1] * v0[1]) / d, (v1[1] * v0[0] - v1[0] * v0[1]) / d];
        let s = len(z);
        if !s.is_finite() || d < 1e-6 {
            z = [1.0, 0.0];
        } else if !(0.25..=4.0).contains(&s) {
            z = scale(z, s.clamp(0.25, 4.0) / s);
        }
        // Translation: the nose tip follows in-plane motion best, but it
        // protrudes, so when the head turns (yaw/pitch, which a 2-D model
        // cannot show) it runs ahead of the face. Where it disagrees with the
        // lower eyelids by much more than expressions explain, trust the lids.
        let lid0 = lerp(n[fcp(7)], n[fcp(25)], 0.5);
        let lid1 = lerp(q[fcp(7)], q[fcp(25)], 0.5);
        let by_lids = Similarity { origin: lid0, target: lid1, z };
        let predicted = by_lids.apply(n[fcp(22)]);
        let r = sub(q[fcp(22)], predicted);
        let tol = 0.08 * fap::schema::iod(n) * len(z);
        let wn = (-(dot(r, r) / (tol * tol).max(1e-6))).exp();
        let target = add(predicted, scale(r, wn));
        if target.iter().any(|v| !v.is_finite()) {
            return Similarity::identity(n[fcp(22)]);
        }
        Similarity { origin: n[fcp(22)], target, z }
    }

    /// Vertex positions for FCPs `q`, without the exact tie-up.
    pub(super) fn place(&self, q: &FcpSet) -> Vec<Point> {
        let sim = self.head_motion(q);
        self.place_controls(&self.controls(q, &sim), &sim)
    }

    /// The FCPs in the head (neutral) frame; in mirrored mode the left half
    /// is replaced by the mirrored motion of the right half.
    pub(super) fn controls(&self, q: &FcpSet, sim: &Similarity) -> FcpSet {
        let n = &self.neutral_fcp;
        let mut c = [[0.0f32; 2]; fap::NUM_FCP];
        for (ci, &qi) in c.iter_mut().zip(q) {
            *ci = sim.invert(qi);
        }
        if self.mode == Mode::Mirrored {
            let ex = self.ex;
            for (r, l) in [(3, 23), (6, 24), (7, 25), (10, 28), (11, 29)] {
                let d = sub(c[fcp(r)], n[fcp(r)]);
                let m = sub(d, scale(ex, 2.0 * dot(d, ex)));
                c[fcp(l)] = add(n[fcp(l)], m);
            }
        }
        c
    }

    /// Vertex positions for head-frame controls `c` under head motion `sim`.
    pub(super) fn place_controls(&self, c: &FcpSet, sim: &Similarity) -> Vec<Point> {
        let n = &self.neutral_fcp;
        let mut pu = Pusher::new(false);
        layout_features(&mut pu, c, n, &self.features);
        let mut head = pu.pts;
        let m = &self.motion;
        head.extend_from_slice(&m.neutral[m.n_feature..]);
        let disp: Vec<Point> = CONTROLS.iter().map(|&j| sub(c[j], n[j])).collect();
        let jaw = sub(c[fcp(2)], n[fcp(2)]);
        for (v, wj, w) in &m.field {
            let mut d = [0.0f32; 2];
            for (wk, dk) in w.iter().zip(&disp) {
                d = add(d, scale(*dk, *wk));
            }
            d = add(scale(jaw, *wj), scale(d, 1.0 - wj));
            head[*v] = add(head[*v], d);
        }
        let mut out = head;
        for (p, rule) in out.iter_mut().zip(&self.topology.rules) {
            if *rule != VertexRule::Fixed {
                *p = sim.apply(*p);
            }
        }
        // Each ring vertex keeps its (rotated, scaled) offset from its outline
        // vertex, so the jaw cannot overtake it, and stays inside the fixed
        // border ring, so no background triangle folds.
        let m = 0.5 * ring_margin(self.width, self.height);
        let (xmax, ymax) = (self.width as f32 - 1.0 - m, self.height as f32 - 1.0 - m);
        let [zr, zi] = sim.z;
        let mo = 2.0 * m;
        let (oxmax, oymax) = (self.width as f32 - 1.0 - mo, self.height as f32 - 1.0 - mo);
        for &o in &self.motion.outline {
            out[o] = [out[o][0].clamp(mo, oxmax.max(mo)), out[o][1].clamp(mo, oymax.max(mo))];
        }
        for &(i, o) in &self.motion.ring {
            let d = sub(self.motion.neutral[i], self.motion.neutral[o]);
            let d = [zr * d[0] - zi * d[1], zi * d[0] + zr * d[1]];
            // Shorten the offset (rather than clamp each axis) so the ring
            // keeps its order along the outline near the frame edge.
            let o = out[o];
            let mut t = 1.0f32;
            for (c, hi) in [(0, xmax.max(m)), (1, ymax.max(m))] {
                if o[c] + d[c] > hi && d[c] > 0.0 {
                    t = t.min((hi - o[c]) / d[c]);
                }
                if o[c] + d[c] < m && d[c] < 0.0 {
                    t = t.min((m - o[c]) / d[c]);
                }
            }
            let p = add(o, scale(d, t.max(0.0)));
            out[i] = [p[0].clamp(m, xmax.max(m)), p[1].clamp(m, ymax.max(m))];
        }
        out
    }

    /// Poses the model for one frame's FCPs. The result never has a folded
    /// or zero-area triangle (every doubled signed area exceeds
    /// [`MIN_AREA2`]·IOD²), whatever a peer sends.
    ///
    /// `q` is **sane** (see [`FaceModel::is_sane`]) when the pose with every
    /// driving tied vertex set to its FCP (in mirrored mode the left half
    /// mirrored) is already strictly fold-free in that sense; then every such
    /// vertex equals its FCP bit for bit. Tracked real faces are sane except
    /// on tracking failures: lids crossed or closed to within a hairline,
    /// the lower lip on or above the upper one, corners inside the lip
    /// mid-points, points far from the face.
    ///
    /// Otherwise, in order, until the mesh is fold-free:
    /// 1. the free skin, outline and head-ring vertices of the folded
    ///    triangles are untangled (every tied vertex still equals its FCP);
    /// 2. [`FaceModel::sanitise`] moves the implausible points in the head
    ///    frame (tied vertices of untouched points still equal their FCPs);
    /// 3. the FCPs that move the folded triangles, then if need be all of
    ///    them, are blended towards the neutral face under the same head
    ///    motion, keeping the largest fold-free share (bisection);
    /// 4. the neutral mesh (checked fold-free when the model was built).
    pub fn pose(&self, q: &FcpSet) -> Mesh {
        let sim = self.head_motion(q);
        let irises =
            self.iris_neutral.map(|i| Iris { centre: sim.apply(i.centre), radius: i.radius * len(sim.z) });
        let mesh = |vertices| Mesh {
            vertices,
            topology: self.topology.clone(),
            width: self.width,
            height: self.height,
            irises,
        };
        let c = self.controls(q, &sim);
        let exact = self.tie(self.place_controls(&c, &sim), q, &[false; fap::NUM_FCP]);
        if !self.folded(&exact) {
            return mesh(exact);
        }
        let mut untangled = exact;
        if self.untangle(&mut untangled) {
            tracing::trace!("pose: skin untangled");
            return mesh(untangled);
        }
        let (c, moved) = self.sanitise(&c);
        let fixed = self.tie(self.place_controls(&c, &sim), q, &moved);
        if !self.folded(&fixed) {
            tracing::trace!("pose: implausible FCPs moved");
            return mesh(fixed);
        }
        // Blend only the FCPs that move the folded triangles, widening the
        // set while the folds move on; the rest of the face keeps its motion.
        let n = &self.neutral_fcp;
        let mut mask = 0u32;
        let mut current = fixed;
        for _ in 0..LOCAL_ROUNDS {
            let grown = mask | self.drivers_of_folds(&current);
            if grown == mask {
                break;
            }
            mask = grown;
            let mut tied = moved;
            for (j, t) in tied.iter_mut().enumerate() {
                *t |= mask & (1 << j) != 0;
            }
            let blend = |t: f32| -> Vec<Point> {
                let mut b = c;
                for (j, bi) in b.iter_mut().enumerate() {
                    if mask & (1 << j) != 0 {
                        *bi = lerp(n[j], *bi, t);
                    }
                }
                self.tie(self.place_controls(&b, &sim), q, &tied)
            };
            let base = blend(0.0);
            if self.folded(&base) {
                current = base;
                continue;
            }
            let (lo, best) = self.largest_fold_free(base, blend);
            tracing::trace!(share = lo, mask, "pose: FCPs near a fold blended towards neutral");
            return mesh(best);
        }
        let blend = |t: f32| -> Vec<Point> {
            let mut b = *n;
            for (bi, ci) in b.iter_mut().zip(&c) {
                *bi = lerp(*bi, *ci, t);
            }
            self.place_controls(&b, &sim)
        };
        let base = blend(0.0);
        if self.folded(&base) {
            tracing::trace!("pose: head-moved neutral folds, neutral mesh used");
            return Mesh { irises: self.iris_neutral, ..self.neutral_mesh.clone() };
        }
        let (lo, best) = self.largest_fold_free(base, blend);
        tracing::trace!(share = lo, "pose: blended towards neutral");
        mesh(best)
    }

    /// Whether `q` is sane: posing it needs no correction, so every driving
    /// tied vertex equals its FCP (the contract of [`FaceModel::pose`]).
    pub fn is_sane(&self, q: &FcpSet) -> bool {
        !self.folded(&self.pose_uncorrected(q).vertices)
    }

    /// The uncorrected pose: tied vertices at their FCPs, folds and all
    /// (what [`FaceModel::pose`] returns for sane input; for diagnostics).
    pub fn pose_uncorrected(&self, q: &FcpSet) -> Mesh {
        let sim = self.head_motion(q);
        let vertices =
            self.tie(self.place_controls(&self.controls(q, &sim), &sim), q, &[false; fap::NUM_FCP]);
        let irises =
            self.iris_neutral.map(|i| Iris { centre: sim.apply(i.centre), radius: i.radius * len(sim.z) });
        Mesh { vertices, topology: self.topology.clone(), width: self.width, height: self.height, irises }
    }

    /// Sets every driving tied vertex whose FCP was not `moved` to the FCP
    /// exactly (the layout put it at the round trip through the head frame).
    pub(super) fn tie(
        &self,
        mut vertices: Vec<Point>,
        q: &FcpSet,
        moved: &[bool; fap::NUM_FCP],
    ) -> Vec<Point> {
        let left: [usize; 5] = [fcp(23), fcp(24), fcp(25), fcp(28), fcp(29)];
        for (p, rule) in vertices.iter_mut().zip(&self.topology.rules) {
            if let VertexRule::Tied(j) = *rule
                && !moved[j]
                && (self.mode == Mode::Independent || !left.contains(&j))
            {
                *p = q[j];
            }
        }
        vertices
    }
}
