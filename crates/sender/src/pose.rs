//! The head pose as a rigid 3-D motion seen by a scaled-orthographic camera.
//!
//! A 2-D similarity cannot carry a head that turns or nods: the nose tip
//! stands in front of the eye corners, so under a 20° turn it moves a third
//! of its depth further sideways than they do, and the far half of the face
//! foreshortens. Measured on the real clips, the similarity left the nose tip
//! — a rigid point — 4 % IOD off on lp_d3 and lp_d9. Here every canonical
//! (frame-1) point carries a depth from a generic face ([`fcp_depth`],
//! anthropometric, not fitted to any clip), and the pose maps
//! `[x, y, z]` through the first two rows of a scaled rotation plus a shift.
//! Near one point the pose is an ordinary affine map ([`Pose::local`]), so
//! templates are still sampled through an [`Affine`].

use crate::warp::Affine;
use fap::schema::{FcpSet, NUM_FCP, iod};

/// `image = r · [x, y, z] + t`, with the rows of `r` orthogonal and of equal
/// length (a scaled rotation's first two rows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rows of the scaled rotation, each `[x, y, z]` coefficients.
    pub r: [[f32; 3]; 2],
    /// Shift, px.
    pub t: [f32; 2],
}

impl Default for Pose {
    fn default() -> Self {
        Pose::IDENTITY
    }
}

/// Depth of each FCP in front of (+) or behind (−) the nose tip, in IOD
/// units, of a generic adult face (after anthropometric means: the nose tip
/// stands ~0.35 IOD in front of the outer eye corners, the lips ~0.15–0.3,
/// the jaw's ends near the ears ~0.9 behind). Only the shape matters for the
/// fit; [`crate::Params::depth`] scales it (0 = a flat face, the similarity).
pub fn fcp_depth(id: usize) -> f32 {
    match id {
        22 => 0.0,                // nose tip
        21 => -0.22,              // bridge
        8 | 26 => -0.30,          // inner eye corners
        9 | 27 => -0.40,          // outer eye corners
        6 | 24 | 7 | 25 => -0.33, // lids
        10 | 28 => -0.26,         // inner brows
        11 | 29 => -0.40,         // outer brows
        1 | 4 => -0.15,           // upper lip
        2 | 5 => -0.20,           // lower lip
        3 | 23 => -0.32,          // mouth corners
        16 => -0.25,              // chin
        15 | 17 => -0.40,         // jaw, near the chin
        14 | 18 => -0.60,
        13 | 19 => -0.80,
        12 | 20 => -0.95, // jaw at the ears
        _ => -0.3,
    }
}

/// Depth (px) of every FCP of the face `init`, scaled by `scale`.
pub fn fcp_depths(init: &FcpSet, scale: f32) -> [f32; NUM_FCP] {
    let d = iod(init).max(1.0) * scale;
    std::array::from_fn(|i| fcp_depth(i + 1) * d)
}

/// Depth (px) at any canonical point: inverse-square-distance weighting of
/// the FCP depths (anchors sit between FCPs: cheeks, glasses, nostrils).
pub fn depth_at(init: &FcpSet, depths: &[f32; NUM_FCP], p: [f32; 2]) -> f32 {
    let (mut sw, mut sz) = (0f32, 0f32);
    let eps = (0.02 * iod(init)).powi(2).max(1e-3);
    for (q, &z) in init.iter().zip(depths) {
        let w = 1.0 / ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + eps);
        sw += w;
        sz += w * z;
    }
    sz / sw
}

impl Pose {
    /// No motion.
    pub const IDENTITY: Pose = Pose { r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], t: [0.0, 0.0] };

    /// The pose of a planar motion (no depth effect).
    pub fn from_affine(m: &Affine) -> Pose {
        Pose { r: [[m.a, m.b, 0.0], [m.c, m.d, 0.0]], t: [m.tx, m.ty] }
    }

    /// Maps canonical `p` of depth `z` into the frame.
    #[inline]
    pub fn apply(&self, p: [f32; 2], z: f32) -> [f32; 2] {
        let [r0, r1] = self.r;
        [
            r0[0] * p[0] + r0[1] * p[1] + r0[2] * z + self.t[0],
            r1[0] * p[0] + r1[1] * p[1] + r1[2] * z + self.t[1],
        ]
    }

    /// The affine map this pose is near points of depth `z`.
    pub fn local(&self, z: f32) -> Affine {
        let [r0, r1] = self.r;
        Affine {
            a: r0[0],
            b: r0[1],
            c: r1[0],
            d: r1[1],
            tx: r0[2] * z + self.t[0],
            ty: r1[2] * z + self.t[1],
        }
    }

    /// Weighted least squares of the eight affine-camera unknowns, then the
    /// nearest scaled rotation (rigid: a head does not shear), then the shift
    /// again; `None` when the points do not determine it.
    pub fn fit(src: &[[f32; 2]], z: &[f32], dst: &[[f32; 2]], w: &[f32]) -> Option<Pose> {
        if w.iter().filter(|&&v| v > 0.0).count() < 4 {
            return None;
        }
        let sw: f64 = w.iter().map(|&v| f64::from(v)).sum();
        let mean =
            |f: &dyn Fn(usize) -> f64| (0..src.len()).map(|k| f64::from(w[k]) * f(k)).sum::<f64>() / sw;
        let ms =
            [mean(&|k| f64::from(src[k][0])), mean(&|k| f64::from(src[k][1])), mean(&|k| f64::from(z[k]))];
        let md = [mean(&|k| f64::from(dst[k][0])), mean(&|k| f64::from(dst[k][1]))];
        let mut m = [[0f64; 3]; 3];
        let mut b = [[0f64; 3]; 2];
        for k in 0..src.len() {
            let wk = f64::from(w[k]);
            let x = [f64::from(src[k][0]) - ms[0], f64::from(src[k][1]) - ms[1], f64::from(z[k]) - ms[2]];
            let u = [f64::from(dst[k][0]) - md[0], f64::from(dst[k][1]) - md[1]];
            for i in 0..3 {
                for j in 0..3 {
                    m[i][j] += wk * x[i] * x[j];
                }
                for (r, bu) in b.iter_mut().zip(u) {
                    r[i] += wk * x[i] * bu;
                }
            }
        }
        // A light ridge on the depth column keeps a nearly planar spread of
        // anchors from inventing rotations (0.1 % of the depth variance).
        m[2][2] *= 1.001;
        if m[2][2] <= 1e-9 {
            return None;
        }
        let inv = invert3(&m)?;
        let solve =
            |bb: &[f64; 3]| -> [f64; 3] { std::array::from_fn(|i| (0..3).map(|j| inv[i][j] * bb[j]).sum()) };
        let a = [solve(&b[0]), solve(&b[1])];
        let r = nearest_scaled_rotation(a)?;
        let t = [
            md[0] - (r[0][0] * ms[0] + r[0][1] * ms[1] + r[0][2] * ms[2]),
            md[1] - (r[1][0] * ms[0] + r[1][1] * ms[1] + r[1][2] * ms[2]),
        ];
        let f = |v: [f64; 3]| v.map(|x| x as f32);
        let pose = Pose { r: [f(r[0]), f(r[1])], t: [t[0] as f32, t[1] as f32] };
        pose.is_sane().then_some(pose)
    }

    /// Scale, from the rows' length.
    pub fn scale(&self) -> f32 {
        self.r[0].iter().map(|v| v * v).sum::<f32>().sqrt()
    }

    fn is_sane(&self) -> bool {
        let s = self.scale();
        self.r.iter().flatten().chain(&self.t).all(|v| v.is_finite()) && (0.5..2.0).contains(&s)
    }

    /// [`Pose::fit`] with iteratively reweighted least squares (Tukey
    /// biweight, cutoff `cut` px), so an anchor dragged by an expression or
    /// an occluder loses its vote. It is started both from the plain
    /// least-squares pose over all points (after a large turn the
    /// similarity's residuals exceed the cutoff nearly everywhere) and from
    /// the robust similarity's inliers, and the lower robust cost wins. The pose's two extra unknowns (turn and nod) are
    /// kept only when they pay for themselves by Akaike's criterion on the
    /// same inliers; else the similarity stands. Leaves the final weights
    /// in `weights`. Returns the robust similarity it started from too
    /// ([`Affine::fit_robust`] of the same points and cutoff, planar), for
    /// a caller that needs both: it is fitted once.
    pub fn fit_robust(
        src: &[[f32; 2]],
        z: &[f32],
        dst: &[[f32; 2]],
        w0: &[f32],
        cut: f32,
        weights: &mut Vec<f32>,
    ) -> (Option<Pose>, Option<Affine>) {
        let sim = Affine::fit_robust(src, dst, w0, cut, weights);
        (Pose::fit_robust_from(src, z, dst, w0, cut, sim, weights), sim)
    }

    /// [`Pose::fit_robust`] given its robust similarity `sim`, whose
    /// weights are in `weights`.
    fn fit_robust_from(
        src: &[[f32; 2]],
        z: &[f32],
        dst: &[[f32; 2]],
        w0: &[f32],
        cut: f32,
        sim: Option<Affine>,
        weights: &mut Vec<f32>,
    ) -> Option<Pose> {
        let sim = sim.map(|m| Pose::from_affine(&m));
        let reweight = |m: &Pose, w: &mut Vec<f32>| -> f64 {
            w.clear();
            let mut cost = 0f64;
            for k in 0..src.len() {
                let p = m.apply(src[k], z[k]);
                let r2 = (p[0] - dst[k][0]).powi(2) + (p[1] - dst[k][1]).powi(2);
                let q = (1.0 - r2 / (cut * cut)).max(0.0);
                w.push(w0[k] * q * q);
                // Tukey's ρ, scaled to 0 at a perfect fit and 1 beyond the cutoff.
                cost += f64::from(w0[k]) * f64::from(1.0 - q * q * q);
            }
            cost
        };
        // Each run starts from the weights in `w`.
        let irls = |w: &mut Vec<f32>| -> Option<(Pose, f64)> {
            let mut pose = Pose::fit(src, z, dst, w)?;
            let mut cost = reweight(&pose, w);
            for _ in 0..5 {
                let Some(n) = Pose::fit(src, z, dst, w) else { break };
                pose = n;
                cost = reweight(&pose, w);
            }
            Some((pose, cost))
        };
        let mut w = w0.to_vec();
        let mut best = irls(&mut w);
        if sim.is_some() {
            let mut w2 = weights.clone();
            if let Some(other) = irls(&mut w2)
                && best.as_ref().is_none_or(|b| other.1 < b.1)
            {
                best = Some(other);
                w = w2;
            }
        }
        let Some((pose, _)) = best else {
            let s = sim?;
            reweight(&s, weights);
            return Some(s);
        };
        // Both models scored on the same points: the pose's inliers.
        let rss = |m: &Pose| -> f64 {
            (0..src.len())
                .filter(|&k| w[k] > 0.0)
                .map(|k| {
                    let p = m.apply(src[k], z[k]);
                    f64::from(w0[k]) * f64::from((p[0] - dst[k][0]).powi(2) + (p[1] - dst[k][1]).powi(2))
                })
                .sum::<f64>()
                .max(1e-9)
        };
        let n = 2.0 * w.iter().filter(|&&v| v > 0.0).count() as f64;
        let aic = |m: &Pose, k: f64| n * rss(m).ln() + 2.0 * k;
        let out_of_plane = pose.r[0][2].hypot(pose.r[1][2]) / pose.scale();
        let keep = n >= 8.0 && out_of_plane < 0.8 && sim.is_none_or(|s| aic(&pose, 6.0) < aic(&s, 4.0));
        if keep {
            *weights = w;
            Some(pose)
        } else {
            let s = sim?;
            reweight(&s, weights);
            Some(s)
        }
    }
}

fn invert3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c = |i: usize, j: usize| {
        let (i1, i2) = ((i + 1) % 3, (i + 2) % 3);
        let (j1, j2) = ((j + 1) % 3, (j + 2) % 3);
        m[i1][j1] * m[i2][j2] - m[i1][j2] * m[i2][j1]
    };
    let det = m[0][0] * c(0, 0) + m[0][1] * c(0, 1) + m[0][2] * c(0, 2);
    let scale = m[0][0] * m[1][1] * m[2][2];
    if !det.is_finite() || det.abs() <= 1e-12 * scale.abs().max(1e-12) {
        return None;
    }
    Some(std::array::from_fn(|i| std::array::from_fn(|j| c(j, i) / det)))
}

/// The scaled rotation rows nearest (Frobenius) to the 2×3 `a`:
/// `s·(a aᵀ)^(-1/2)·a` with `s` the mean singular value.
fn nearest_scaled_rotation(a: [[f64; 3]; 2]) -> Option<[[f64; 3]; 2]> {
    let dot = |u: &[f64; 3], v: &[f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let (p, q, r) = (dot(&a[0], &a[0]), dot(&a[0], &a[1]), dot(&a[1], &a[1]));
    let det = p * r - q * q;
    if det <= 1e-12 {
        return None;
    }
    let sd = det.sqrt();
    let st = (p + r + 2.0 * sd).sqrt(); // σ1 + σ2
    // sqrt(M) = (M + sd·I) / st; its inverse, for M = [[p, q], [q, r]]:
    let (m00, m01, m11) = ((p + sd) / st, q / st, (r + sd) / st);
    let idet = m00 * m11 - m01 * m01;
    let (i00, i01, i11) = (m11 / idet, -m01 / idet, m00 / idet);
    let s = st / 2.0;
    Some([
        std::array::from_fn(|j| s * (i00 * a[0][j] + i01 * a[1][j])),
        std::array::from_fn(|j| s * (i01 * a[0][j] + i11 * a[1][j])),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use fap::schema::fcp;
    use proptest::prelude::*;

    fn rot(yaw: f32, pitch: f32, roll: f32, s: f32) -> [[f32; 3]; 2] {
        let (cy, sy) = (yaw.cos(), yaw.sin());
        let (cp, sp) = (pitch.cos(), pitch.sin());
        let (cr, sr) = (roll.cos(), roll.sin());
        // R = Rz(roll) · Rx(pitch) · Ry(yaw); first two rows.
        let ry = [[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]];
        let rx = [[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]];
        let rz = [[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]];
        let mul = |a: [[f32; 3]; 3], b: [[f32; 3]; 3]| -> [[f32; 3]; 3] {
            std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
        };
        let m = mul(rz, mul(rx, ry));
        [m[0].map(|v| v * s), m[1].map(|v| v * s)]
    }

    fn cloud() -> (Vec<[f32; 2]>, Vec<f32>) {
        // A face-like spread: 40 points, depth curving back from the centre.
        let mut src = Vec::new();
        let mut z = Vec::new();
        for k in 0..40 {
            let (x, y) = (200.0 + (k % 8) as f32 * 20.0, 150.0 + (k / 8) as f32 * 25.0);
            src.push([x, y]);
            let (dx, dy) = ((x - 270.0) / 140.0, (y - 200.0) / 140.0);
            z.push(-140.0 * (0.6 * dx * dx + 0.3 * dy * dy) + if k == 19 { 30.0 } else { 0.0 });
        }
        (src, z)
    }

    proptest! {
        /// The fit recovers any rigid turn, nod and tilt exactly from exact points.
        #[test]
        fn recovers_a_rigid_pose(yaw in -0.6f32..0.6, pitch in -0.4f32..0.4, roll in -0.3f32..0.3,
                                 s in 0.8f32..1.25, tx in -30f32..30.0, ty in -30f32..30.0) {
            let (src, z) = cloud();
            let truth = Pose { r: rot(yaw, pitch, roll, s), t: [tx, ty] };
            let dst: Vec<_> = src.iter().zip(&z).map(|(p, &d)| truth.apply(*p, d)).collect();
            let w = vec![1.0; src.len()];
            let mut ws = Vec::new();
            let fit = Pose::fit_robust(&src, &z, &dst, &w, 3.0, &mut ws).0.unwrap();
            for (p, &d) in src.iter().zip(&z) {
                let (a, b) = (fit.apply(*p, d), truth.apply(*p, d));
                prop_assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 0.05, "{a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn an_outlier_loses_its_vote() {
        let (src, z) = cloud();
        let truth = Pose { r: rot(0.35, 0.1, 0.05, 1.1), t: [5.0, -3.0] };
        let mut dst: Vec<_> = src.iter().zip(&z).map(|(p, &d)| truth.apply(*p, d)).collect();
        dst[3][1] += 25.0;
        dst[11][0] -= 18.0;
        let mut ws = Vec::new();
        let fit = Pose::fit_robust(&src, &z, &dst, &vec![1.0; src.len()], 3.0, &mut ws).0.unwrap();
        assert_eq!((ws[3], ws[11]), (0.0, 0.0));
        let p = fit.apply(src[19], z[19]);
        let q = truth.apply(src[19], z[19]);
        assert!((p[0] - q[0]).hypot(p[1] - q[1]) < 0.05, "{p:?} vs {q:?}");
    }

    #[test]
    fn a_similarity_fits_a_flat_face_as_before() {
        let (src, _) = cloud();
        let z = vec![0.0; src.len()];
        let sim = Affine { a: 0.98, b: -0.17, c: 0.17, d: 0.98, tx: 12.0, ty: -4.0 };
        let dst: Vec<_> = src.iter().map(|p| sim.apply(*p)).collect();
        // Flat: the depth column cannot be fitted, so no pose.
        assert!(Pose::fit(&src, &z, &dst, &vec![1.0; src.len()]).is_none());
        let local = Pose::from_affine(&sim).local(0.0);
        assert_eq!(local, sim);
    }

    #[test]
    fn depths_put_the_nose_in_front() {
        let seq =
            std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
        let gt = std::fs::read_to_string(seq.join("fcp_gt.json")).unwrap();
        let init: FcpSet = fap::Tracks::from_json(&gt).unwrap().frames[0];
        let d = fcp_depths(&init, 1.0);
        assert!(d[fcp(22)] > d[fcp(21)] && d[fcp(21)] > d[fcp(9)] && d[fcp(9)] > d[fcp(12)]);
        // Interpolated depth at an FCP is (nearly) its own.
        let z = depth_at(&init, &d, init[fcp(22)]);
        assert!(z.abs() < 0.05 * iod(&init), "{z}");
    }
}
