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

/// The face frame's map, model coordinates → pixels: the one 2-D
/// similarity type ([`fap::similarity`]), in translation form when fitted.
pub use fap::similarity::Similarity;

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
        let t = Similarity::from_parts([scale * tilt.cos(), scale * tilt.sin()], [200.0, 150.0]);
        s.map(|q| t.apply(q))
    }

    #[test]
    fn similarity_fit_recovers_a_transform_and_inverts() {
        let src = face(0.0, 0.0, 1.0);
        let t = Similarity::from_parts([1.2, 0.3], [5.0, -3.0]);
        let dst = src.map(|q| t.apply(q));
        let f = Similarity::fit(&src, &dst, &[1.0; NUM_FCP]);
        assert!((f.z[0] - t.z[0]).abs() < 1e-2 && (f.z[1] - t.z[1]).abs() < 1e-2);
        assert!((f.target[0] - t.target[0]).abs() < 1e-2);
        let back = f.inverse().apply(dst[3]);
        assert!((back[0] - src[3][0]).abs() < 1e-4 && (back[1] - src[3][1]).abs() < 1e-4);
    }
}
