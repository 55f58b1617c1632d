//! A point distribution model of all 29 FCPs (Cootes et al.'s active shape
//! model), so the automatic initialisation cannot put a point where no face
//! has one: each point's own match is noisy (an outline point on a plain
//! cheek has nothing to match), the 29 together are tightly constrained.
//!
//! Shapes are aligned to the mean by a similarity transform; the mean is
//! centred with an inter-ocular distance (points 9–27) of 1, so the modes and
//! the regularisation are in IOD units and one model serves every face size.

use fap::schema::{FcpSet, NUM_FCP, Point};
use serde::{Deserialize, Serialize};

/// Coordinates of one shape: x then y of each point in id order.
const DIM: usize = 2 * NUM_FCP;

/// `p ↦ (a·x − b·y + tx, b·x + a·y + ty)`: scale, rotation, translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Similarity {
    /// Scale times cos(angle).
    pub a: f32,
    /// Scale times sin(angle).
    pub b: f32,
    /// Translation x.
    pub tx: f32,
    /// Translation y.
    pub ty: f32,
}

impl Similarity {
    /// Maps one point.
    pub fn apply(&self, p: Point) -> Point {
        [self.a * p[0] - self.b * p[1] + self.tx, self.b * p[0] + self.a * p[1] + self.ty]
    }

    /// The inverse map (a degenerate transform maps everything to the origin
    /// rather than to NaN).
    pub fn inverse(&self) -> Similarity {
        let d = (self.a * self.a + self.b * self.b).max(1e-12);
        let (a, b) = (self.a / d, -self.b / d);
        Similarity { a, b, tx: -(a * self.tx - b * self.ty), ty: -(b * self.tx + a * self.ty) }
    }

    /// Scale factor.
    pub fn scale(&self) -> f32 {
        self.a.hypot(self.b)
    }

    /// Least-squares similarity taking `src[i]` to `dst[i]`, point `i`
    /// counted with weight `w[i]`.
    pub fn fit(src: &[Point], dst: &[Point], w: &[f32]) -> Similarity {
        let sw: f32 = w.iter().sum::<f32>().max(1e-12);
        let mean = |p: &[Point]| {
            let (x, y) = p.iter().zip(w).fold((0.0, 0.0), |(x, y), (q, &wi)| (x + wi * q[0], y + wi * q[1]));
            [x / sw, y / sw]
        };
        let (ms, md) = (mean(src), mean(dst));
        let (mut num_a, mut num_b, mut den) = (0.0f32, 0.0f32, 0.0f32);
        for ((s, d), &wi) in src.iter().zip(dst).zip(w) {
            let (sx, sy) = (s[0] - ms[0], s[1] - ms[1]);
            let (dx, dy) = (d[0] - md[0], d[1] - md[1]);
            num_a += wi * (sx * dx + sy * dy);
            num_b += wi * (sx * dy - sy * dx);
            den += wi * (sx * sx + sy * sy);
        }
        let den = den.max(1e-12);
        let (a, b) = (num_a / den, num_b / den);
        Similarity { a, b, tx: md[0] - (a * ms[0] - b * ms[1]), ty: md[1] - (b * ms[0] + a * ms[1]) }
    }
}

/// The model: `shape ≈ T(mean + Σ c_j · modes[j])` with `T` a similarity.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Pdm {
    /// Mean shape, centred, IOD 1.
    pub mean: Vec<Point>,
    /// Orthonormal modes, `2·29` coordinates each (x, y per point).
    pub modes: Vec<Vec<f32>>,
    /// Variance of each mode's coefficient over the training shapes.
    pub variances: Vec<f32>,
}

impl Pdm {
    /// The model shape for coefficients `c`, in model coordinates.
    pub fn shape(&self, c: &[f32]) -> FcpSet {
        let mut out = [[0.0; 2]; NUM_FCP];
        for (i, o) in out.iter_mut().enumerate() {
            let (mut x, mut y) = (self.mean[i][0], self.mean[i][1]);
            for (m, &cj) in self.modes.iter().zip(c) {
                x += cj * m[2 * i];
                y += cj * m[2 * i + 1];
            }
            *o = [x, y];
        }
        out
    }

    /// The model shape nearest to `target` (pixels): point `i` trusted with
    /// weight `w[i]` in 0..=1 (an untrusted point is filled in from the
    /// others), coefficients shrunk towards the mean by `lambda` (IOD²; the
    /// ridge term: `c_j · var_j / (var_j + lambda)`) and clamped to ±3 SD.
    /// Returns the shape in pixels and the similarity from model to pixels.
    pub fn fit(&self, target: &FcpSet, w: &[f32; NUM_FCP], lambda: f32) -> (FcpSet, Similarity) {
        let mut c = vec![0.0f32; self.modes.len()];
        let mut t = Similarity::fit(&self.mean, target, w);
        for _ in 0..6 {
            let model = self.shape(&c);
            t = Similarity::fit(&model, target, w);
            let inv = t.inverse();
            let mut d = [0.0f32; DIM];
            for i in 0..NUM_FCP {
                let y = inv.apply(target[i]);
                // Untrusted points take the current model's place (EM-style
                // imputation), so they neither pull nor get ignored wholesale.
                let wi = w[i].clamp(0.0, 1.0);
                d[2 * i] = wi * y[0] + (1.0 - wi) * model[i][0] - self.mean[i][0];
                d[2 * i + 1] = wi * y[1] + (1.0 - wi) * model[i][1] - self.mean[i][1];
            }
            for ((cj, m), &v) in c.iter_mut().zip(&self.modes).zip(&self.variances) {
                let proj: f32 = m.iter().zip(&d).map(|(a, b)| a * b).sum();
                let lim = 3.0 * v.sqrt();
                *cj = (proj * v / (v + lambda.max(0.0))).clamp(-lim, lim);
            }
        }
        let model = self.shape(&c);
        let mut out = model;
        for q in out.iter_mut() {
            *q = t.apply(*q);
        }
        (out, t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fap::schema::fcp;

    fn face(open: f32, tilt: f32, scale: f32) -> FcpSet {
        let mut s = [[0.0f32; 2]; NUM_FCP];
        for (i, q) in s.iter_mut().enumerate() {
            let a = i as f32 * 0.7;
            *q = [a.cos(), a.sin() * 0.8];
        }
        s[fcp(9)] = [-0.5, -0.3];
        s[fcp(27)] = [0.5, -0.3];
        s[fcp(2)][1] += open;
        let t = Similarity { a: scale * tilt.cos(), b: scale * tilt.sin(), tx: 200.0, ty: 150.0 };
        s.map(|q| t.apply(q))
    }

    #[test]
    fn similarity_fit_recovers_a_transform_and_inverts() {
        let src = face(0.0, 0.0, 1.0);
        let t = Similarity { a: 1.2, b: 0.3, tx: 5.0, ty: -3.0 };
        let dst = src.map(|q| t.apply(q));
        let f = Similarity::fit(&src, &dst, &[1.0; NUM_FCP]);
        assert!((f.a - t.a).abs() < 1e-2 && (f.b - t.b).abs() < 1e-2 && (f.tx - t.tx).abs() < 1e-2);
        let back = f.inverse().apply(dst[3]);
        assert!((back[0] - src[3][0]).abs() < 1e-4 && (back[1] - src[3][1]).abs() < 1e-4);
    }
}
