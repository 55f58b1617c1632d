//! A point distribution model of the mouth, so one bad match cannot pull a
//! point off the mouth.
//!
//! Each of the four tracked mouth points (upper lip, lower lip, the two
//! corners) is matched on its own, and each fails in its own way: an open
//! mouth's teeth look like the closed lower lip, a corner slides along the
//! lip line onto the cheek. Together they are far more constrained: a jaw
//! opening moves the lower lip down and the corners half as far, a smile
//! moves both corners out and up. The model ([`MouthModel`], Cootes et al.'s
//! active shape model, PCA of reference shapes: `bench/train_mouth_model.py`)
//! holds those modes. Each frame the tracked mouth is fitted to it robustly
//! (Tukey biweight on each point's residual, at 4.685 times the residual
//! noise the model leaves on its training shapes) and a point the fit
//! rejects is replaced by where the model puts it from the others.
//!
//! Displacements are from the face's first frame, in its head coordinates,
//! in units of its inter-ocular distance, so one model serves every face.
//! Off by default ([`crate::Params::mouth_model`]): a model trained on half
//! of the shared clips made the other half's mouths worse. What it lacks,
//! measured: mouths that start open (st_aoc: displacements from an open
//! first frame are outside the model), one-sided smiles absent from the
//! training half, and the tracker's own residual scale (the model's noise
//! is dlib's, 0.014 IOD, tighter than our points agree with any model).

use serde::Deserialize;

/// The shipped model, trained on the references of the shared clips.
const DEFAULT_MODEL: &str = include_str!("../mouth_model.json");

/// Tukey's biweight constant (95 % efficiency under Gaussian noise).
const TUKEY: f32 = 4.685;

/// Mouth point distribution model: `x ≈ mean + Σ b_j · modes[j]`, with
/// `x` the 8 displacement coordinates of points 1, 2, 3, 23 (x then y each).
#[derive(Debug, Clone, Deserialize)]
pub struct MouthModel {
    /// FCP ids, in the order of the coordinates.
    pub points: Vec<usize>,
    /// Mean displacement.
    pub mean: Vec<f32>,
    /// Orthonormal modes, 8 coordinates each.
    pub modes: Vec<Vec<f32>>,
    /// Variance of each mode's coefficient.
    pub variances: Vec<f32>,
    /// RMS per coordinate of what the modes leave (IOD units).
    pub noise: f32,
}

/// Why a model file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ShapeError {
    /// Not JSON of the model's layout.
    #[error("mouth model: {0}")]
    Json(#[from] serde_json::Error),
    /// Sizes or values that do not make a model.
    #[error("mouth model: {0}")]
    Invalid(String),
}

impl MouthModel {
    /// The model trained on the shared clips' references (built in).
    pub fn builtin() -> MouthModel {
        // The file is checked by `builtin_model_is_valid` below.
        MouthModel::from_json(DEFAULT_MODEL).unwrap_or_else(|e| panic!("built-in {e}"))
    }

    /// Reads and checks a model written by `bench/train_mouth_model.py`.
    pub fn from_json(text: &str) -> Result<MouthModel, ShapeError> {
        let m: MouthModel = serde_json::from_str(text)?;
        let bad = |s: &str| Err(ShapeError::Invalid(s.to_string()));
        if m.points != [1, 2, 3, 23] {
            return bad("points must be [1, 2, 3, 23]");
        }
        if m.mean.len() != 8 || m.modes.iter().any(|v| v.len() != 8) {
            return bad("mean and modes need 8 coordinates");
        }
        if m.modes.is_empty() || m.modes.len() > 6 || m.variances.len() != m.modes.len() {
            return bad("1 to 6 modes, one variance each");
        }
        let finite = m.mean.iter().chain(m.modes.iter().flatten()).all(|v| v.is_finite());
        if !finite || !m.variances.iter().all(|v| *v > 0.0) || m.noise.is_nan() || m.noise <= 0.0 {
            return bad("values must be finite, variances and noise positive");
        }
        Ok(m)
    }

    /// Fits the mouth `x` (displacements of points 1, 2, 3, 23, IOD units)
    /// robustly, each point weighted by its match confidence `conf` (0..=1)
    /// times its Tukey weight; returns the model's shape and which points
    /// it rejects (Tukey weight 0: beyond the cutoff from the fit).
    #[allow(clippy::needless_range_loop)] // matrix code: indices read as the maths
    pub fn fit(&self, x: &[[f32; 2]; 4], conf: [f32; 4]) -> ([[f32; 2]; 4], [bool; 4]) {
        let m = self.modes.len();
        let cut = TUKEY * self.noise * std::f32::consts::SQRT_2;
        let conf = conf.map(|c| c.clamp(0.05, 1.0));
        let mut w = conf;
        let mut tukey = [1f32; 4];
        let mut b = vec![0f32; m];
        let mut recon = [[0f32; 2]; 4];
        for _ in 0..5 {
            // (Pᵀ W P + σ² Λ⁻¹) b = Pᵀ W (x − mean)
            let mut a = vec![vec![0f64; m + 1]; m];
            for (i, row) in a.iter_mut().enumerate() {
                row[i] += f64::from(self.noise * self.noise / self.variances[i]);
            }
            for p in 0..4 {
                for c in 0..2 {
                    let r = 2 * p + c;
                    let y = f64::from(x[p][c] - self.mean[r]);
                    let wp = f64::from(w[p]);
                    for i in 0..m {
                        let pi = f64::from(self.modes[i][r]);
                        for j in 0..m {
                            a[i][j] += wp * pi * f64::from(self.modes[j][r]);
                        }
                        a[i][m] += wp * pi * y;
                    }
                }
            }
            let Some(sol) = solve(a) else { break };
            b = sol.iter().map(|&v| v as f32).collect();
            for (p, q) in recon.iter_mut().enumerate() {
                for (c, v) in q.iter_mut().enumerate() {
                    let r = 2 * p + c;
                    *v = self.mean[r] + (0..m).map(|j| b[j] * self.modes[j][r]).sum::<f32>();
                }
            }
            for p in 0..4 {
                let e = (x[p][0] - recon[p][0]).hypot(x[p][1] - recon[p][1]);
                let q = (1.0 - (e / cut).powi(2)).max(0.0);
                tukey[p] = q * q;
                w[p] = conf[p] * q * q;
            }
        }
        (recon, tukey.map(|v| v == 0.0))
    }
}

/// Gaussian elimination with partial pivoting on an augmented `m × (m+1)` system.
#[allow(clippy::needless_range_loop)]
fn solve(mut a: Vec<Vec<f64>>) -> Option<Vec<f64>> {
    let m = a.len();
    for c in 0..m {
        let piv = (c..m).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[piv][c].abs() < 1e-12 {
            return None;
        }
        a.swap(c, piv);
        for r in c + 1..m {
            let f = a[r][c] / a[c][c];
            for k in c..=m {
                a[r][k] -= f * a[c][k];
            }
        }
    }
    let mut x = vec![0f64; m];
    for r in (0..m).rev() {
        let s: f64 = (r + 1..m).map(|k| a[r][k] * x[k]).sum();
        x[r] = (a[r][m] - s) / a[r][r];
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(m: &MouthModel, b: &[f32]) -> [[f32; 2]; 4] {
        std::array::from_fn(|p| {
            std::array::from_fn(|c| {
                let r = 2 * p + c;
                m.mean[r] + b.iter().zip(&m.modes).map(|(bj, v)| bj * v[r]).sum::<f32>()
            })
        })
    }

    #[test]
    fn builtin_model_is_valid() {
        let m = MouthModel::builtin();
        assert!(m.modes.len() >= 2 && m.noise < 0.05, "{m:?}");
    }

    #[test]
    fn a_shape_of_the_model_is_kept_and_one_bad_point_is_rejected() {
        let m = MouthModel::builtin();
        // A wide opening (two standard deviations of the first mode).
        let b: Vec<f32> =
            m.variances.iter().enumerate().map(|(j, v)| if j == 0 { 2.0 * v.sqrt() } else { 0.0 }).collect();
        let good = shape(&m, &b);
        let (recon, out) = m.fit(&good, [1.0; 4]);
        assert_eq!(out, [false; 4]);
        for (a, b) in recon.iter().zip(&good) {
            assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 0.01, "{a:?} vs {b:?}");
        }
        // The lower lip snapped back up to the closed mouth (the teeth's edge).
        let mut bad = good;
        bad[1][1] = 0.0;
        let (recon, out) = m.fit(&bad, [1.0, 0.5, 1.0, 1.0]);
        assert_eq!(out, [false, true, false, false], "{recon:?}");
        assert!((recon[1][1] - good[1][1]).abs() < 0.25 * good[1][1].abs(), "{recon:?} vs {good:?}");
    }

    #[test]
    fn bad_model_files_are_refused() {
        assert!(MouthModel::from_json("{").is_err());
        let mut v: serde_json::Value = serde_json::from_str(DEFAULT_MODEL).unwrap();
        v["noise"] = serde_json::json!(0.0);
        let e = MouthModel::from_json(&v.to_string()).unwrap_err().to_string();
        assert!(e.contains("positive"), "{e}");
        v["noise"] = serde_json::json!(0.01);
        v["mean"] = serde_json::json!([0.0]);
        assert!(MouthModel::from_json(&v.to_string()).is_err());
    }
}
