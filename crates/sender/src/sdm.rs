//! Discriminative refinement of a fitted shape: a cascade of linear
//! regressors from local appearance to a shape update (the Supervised
//! Descent Method, Xiong & De la Torre, CVPR 2013).
//!
//! The template fit ([`crate::fit`]) asks every point "where does your mean
//! patch match best", which a plain cheek or a shadowed jaw answers badly.
//! A regressor instead learns, from thousands of deliberately misplaced
//! training shapes, which appearance around *all 29* points goes with which
//! correction, so one point's strong edge can move its weak neighbours. Each
//! stage samples a gradient-orientation histogram around every current
//! point in the face's own similarity frame (so scale and roll do not change
//! it) and adds `W · features` to the shape; later stages see smaller
//! errors and look closer.

use crate::fit::Pyramid;
use crate::pdm::{Pdm, Similarity};
use base64::Engine;
use base64::engine::general_purpose::STANDARD as BASE64;
use fap::schema::{FcpSet, NUM_FCP};
use serde::{Deserialize, Serialize};

/// Orientation bins per cell (signed gradient direction: a dark-to-light
/// edge and its opposite are different features on a face).
const BINS: usize = 8;
/// Cells per side of a point's patch.
const CELLS: usize = 2;
/// Descriptor length per point.
pub const PER_POINT: usize = CELLS * CELLS * BINS;
/// Shape-update length: x, y of each point in the face's frame (IOD units).
pub const OUT: usize = 2 * NUM_FCP;

/// How one stage looks at the image (chosen on a tuning half).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StageCfg {
    /// Sample spacing, IOD units.
    pub step: f32,
    /// Samples per cell side (a patch is `CELLS · cell` samples across).
    pub cell: usize,
}

/// One trained stage: its sampling and the linear map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "StageFile", into = "StageFile")]
pub struct Stage {
    /// How the stage samples.
    pub cfg: StageCfg,
    /// Row-major `(29 · PER_POINT + 1) × 58`: the last row is the bias.
    pub w: Vec<f32>,
}

/// A stage as stored: weights quantised to 16-bit integers with one scale
/// per output column (the error is below 1/32767 of the column's largest
/// weight), little-endian, base64: 2.7 characters a weight instead of ~11
/// for JSON floats, so the shipped model stays small.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct StageFile {
    cfg: StageCfg,
    scale: Vec<f32>,
    q: String,
}

impl From<Stage> for StageFile {
    fn from(s: Stage) -> StageFile {
        let mut scale = vec![0.0f32; OUT];
        for row in s.w.chunks_exact(OUT) {
            for (m, v) in scale.iter_mut().zip(row) {
                *m = m.max(v.abs());
            }
        }
        scale.iter_mut().for_each(|m| *m = m.max(1e-12) / 32767.0);
        let bytes: Vec<u8> = s
            .w
            .chunks_exact(OUT)
            .flat_map(|row| row.iter().zip(&scale).map(|(v, m)| (v / m).round() as i16).collect::<Vec<_>>())
            .flat_map(i16::to_le_bytes)
            .collect();
        StageFile { cfg: s.cfg, scale, q: BASE64.encode(bytes) }
    }
}

impl From<StageFile> for Stage {
    fn from(f: StageFile) -> Stage {
        // Bad base64 or a length mismatch leaves a weight count that
        // `Cascade::check` rejects after loading.
        let q: Vec<i16> = BASE64
            .decode(f.q.as_bytes())
            .unwrap_or_default()
            .chunks_exact(2)
            .map(|b| i16::from_le_bytes([b[0], b[1]]))
            .collect();
        let w = q
            .chunks(OUT)
            .flat_map(|row| row.iter().zip(&f.scale).map(|(&v, m)| f32::from(v) * m).collect::<Vec<_>>())
            .collect();
        Stage { cfg: f.cfg, w }
    }
}

/// The trained cascade.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Cascade {
    /// Stages, applied in order.
    pub stages: Vec<Stage>,
    /// After every stage, replace the shape by the shape model's nearest
    /// shape with this ridge constant (none: the regressor's shape as is).
    #[serde(default)]
    pub project: Option<f32>,
    /// Starts refined at run time: the given shape and the first
    /// `starts − 1` of [`MULTI_START`]'s moves of it; the answer is the
    /// per-coordinate median (one start that slides onto the wrong edge is
    /// outvoted).
    #[serde(default = "one")]
    pub starts: usize,
}

fn one() -> usize {
    1
}

/// Run-time start moves: shift x, shift y (IOD), log-scale, rotation (rad),
/// about the spread of the training starts.
pub const MULTI_START: [[f32; 4]; 8] = [
    [0.05, 0.0, 0.0, 0.0],
    [-0.05, 0.0, 0.0, 0.0],
    [0.0, 0.05, 0.0, 0.0],
    [0.0, -0.05, 0.0, 0.0],
    [0.0, 0.0, 0.05, 0.0],
    [0.0, 0.0, -0.05, 0.0],
    [0.0, 0.0, 0.0, 0.07],
    [0.0, 0.0, 0.0, -0.07],
];

/// Feature length of one stage, bias included.
pub const DIM: usize = NUM_FCP * PER_POINT + 1;

/// Gradient-orientation histograms around every point of `shape` (pixels):
/// for point `i`, a `(CELLS·cell + 2)²` grid spaced `cfg.step` in the face's
/// frame `t`, central differences, magnitude split between the two nearest
/// of [`BINS`] directions, summed per cell, then normalised per point
/// (SIFT-style: unit length, clipped at 0.2, unit length again) so contrast
/// and lighting level drop out. Ends with a constant 1 (the bias).
pub fn describe(
    pyr: &Pyramid,
    t: &Similarity,
    shape: &FcpSet,
    cfg: &StageCfg,
    out: &mut Vec<f32>,
    buf: &mut Vec<f32>,
) {
    out.clear();
    let inv = t.inverse();
    let n = CELLS * cfg.cell;
    let g = n + 2;
    for p in shape {
        let c = inv.apply(*p);
        pyr.sample_raw(t, c, cfg.step, g, buf);
        let mut h = [0.0f32; PER_POINT];
        for y in 0..n {
            for x in 0..n {
                let (yy, xx) = (y + 1, x + 1);
                let dx = buf[yy * g + xx + 1] - buf[yy * g + xx - 1];
                let dy = buf[(yy + 1) * g + xx] - buf[(yy - 1) * g + xx];
                let m = dx.hypot(dy);
                if m < 1e-6 {
                    continue;
                }
                let a = (dy.atan2(dx) / std::f32::consts::TAU).rem_euclid(1.0) * BINS as f32;
                let b0 = (a.floor() as usize) % BINS;
                let f = a - a.floor();
                let cell = (y / cfg.cell) * CELLS + x / cfg.cell;
                h[cell * BINS + b0] += m * (1.0 - f);
                h[cell * BINS + (b0 + 1) % BINS] += m * f;
            }
        }
        let unit = |h: &mut [f32; PER_POINT]| {
            // The floor keeps a flat patch (a noise-only histogram) small
            // instead of blowing its noise up to unit length.
            let s = h.iter().map(|v| v * v).sum::<f32>().sqrt() + 4.0 * (n * n) as f32;
            h.iter_mut().for_each(|v| *v /= s);
        };
        unit(&mut h);
        h.iter_mut().for_each(|v| *v = v.min(0.2));
        let s = h.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-6);
        h.iter_mut().for_each(|v| *v /= s);
        out.extend_from_slice(&h);
    }
    out.push(1.0);
}

/// `shape` moved by `d` (58 values, face-frame IOD units) through `t`.
pub fn apply_update(shape: &FcpSet, t: &Similarity, d: &[f32]) -> FcpSet {
    let inv = t.inverse();
    let mut out = *shape;
    for (i, q) in out.iter_mut().enumerate() {
        let c = inv.apply(*q);
        *q = t.apply([c[0] + d[2 * i], c[1] + d[2 * i + 1]]);
    }
    out
}

/// `x · W` for a row vector `x` and row-major `W` with [`OUT`] columns.
pub fn times(x: &[f32], w: &[f32]) -> [f32; OUT] {
    let mut d = [0.0f32; OUT];
    for (&xi, row) in x.iter().zip(w.chunks_exact(OUT)) {
        if xi != 0.0 {
            d.iter_mut().zip(row).for_each(|(o, r)| *o += xi * r);
        }
    }
    d
}

impl Cascade {
    /// Checks the stage sizes after loading a file.
    pub fn check(&self) -> Result<(), String> {
        for (i, s) in self.stages.iter().enumerate() {
            if s.w.len() != DIM * OUT {
                return Err(format!("refine stage {i}: {} weights, expected {}", s.w.len(), DIM * OUT));
            }
            if s.cfg.cell == 0 || s.cfg.cell > 16 || s.cfg.step.is_nan() || s.cfg.step <= 0.0 {
                return Err(format!(
                    "refine stage {i}: cell {} (expected 1–16), step {} (expected > 0)",
                    s.cfg.cell, s.cfg.step
                ));
            }
        }
        Ok(())
    }

    /// Refines `shape` (pixels) on `pyr`; each stage samples in the face
    /// frame given by the similarity from `pdm`'s mean shape.
    /// `stages` limits how many stages run (evaluation of a prefix).
    pub fn refine(&self, pyr: &Pyramid, pdm: &Pdm, shape: &FcpSet, stages: usize) -> FcpSet {
        if self.starts <= 1 {
            return self.refine_one(pyr, pdm, shape, stages);
        }
        let t = Similarity::fit(&pdm.mean, shape, &[1.0; NUM_FCP]);
        let iod = t.scale();
        let n = NUM_FCP as f32;
        let c = shape.iter().fold([0.0, 0.0], |c, q| [c[0] + q[0] / n, c[1] + q[1] / n]);
        let mut outs = vec![self.refine_one(pyr, pdm, shape, stages)];
        for m in MULTI_START.iter().take(self.starts - 1) {
            let (a, b) = (m[2].exp() * m[3].cos(), m[2].exp() * m[3].sin());
            let moved = shape.map(|q| {
                let (x, y) = (q[0] - c[0], q[1] - c[1]);
                [c[0] + a * x - b * y + m[0] * iod, c[1] + b * x + a * y + m[1] * iod]
            });
            outs.push(self.refine_one(pyr, pdm, &moved, stages));
        }
        let mut out = *shape;
        let mut v = Vec::with_capacity(outs.len());
        for (i, q) in out.iter_mut().enumerate() {
            for (k, qk) in q.iter_mut().enumerate() {
                v.clear();
                v.extend(outs.iter().map(|o| o[i][k]));
                v.sort_by(f32::total_cmp);
                let h = v.len() / 2;
                *qk = if v.len() % 2 == 1 { v[h] } else { 0.5 * (v[h - 1] + v[h]) };
            }
        }
        out
    }

    fn refine_one(&self, pyr: &Pyramid, pdm: &Pdm, shape: &FcpSet, stages: usize) -> FcpSet {
        let mut s = *shape;
        self.walk(pyr, pdm, shape, stages, |q| s = *q);
        s
    }

    /// One start refined through every stage, the shape after each prefix:
    /// `[shape, after 1 stage, …, after all]` — what [`Cascade::refine`]
    /// returns for each `stages` when [`Cascade::starts`] is 1, in one pass
    /// instead of one per prefix (choosing how many stages to ship).
    pub fn refine_trace(&self, pyr: &Pyramid, pdm: &Pdm, shape: &FcpSet) -> Vec<FcpSet> {
        let mut out = vec![*shape];
        self.walk(pyr, pdm, shape, usize::MAX, |q| out.push(*q));
        out
    }

    /// Runs up to `stages` stages from `shape`, handing each stage's result to `seen`.
    fn walk(&self, pyr: &Pyramid, pdm: &Pdm, shape: &FcpSet, stages: usize, mut seen: impl FnMut(&FcpSet)) {
        let (mut x, mut buf) = (Vec::with_capacity(DIM), Vec::new());
        let mut s = *shape;
        for st in self.stages.iter().take(stages) {
            let t = Similarity::fit(&pdm.mean, &s, &[1.0; NUM_FCP]);
            describe(pyr, &t, &s, &st.cfg, &mut x, &mut buf);
            s = self.constrain(pdm, apply_update(&s, &t, &times(&x, &st.w)));
            seen(&s);
        }
    }

    /// The shape model's nearest shape to `s` when [`Cascade::project`] is set.
    pub fn constrain(&self, pdm: &Pdm, s: FcpSet) -> FcpSet {
        match self.project {
            Some(l) => pdm.fit(&s, &[1.0; NUM_FCP], l).0,
            None => s,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantised_stage_round_trips_within_a_level() {
        let w: Vec<f32> = (0..DIM * OUT).map(|i| ((i as f32 * 0.37).sin()) * 0.01).collect();
        let s = Stage { cfg: StageCfg { step: 0.05, cell: 4 }, w };
        let back: Stage = serde_json::from_str(&serde_json::to_string(&s).unwrap()).unwrap();
        assert_eq!(back.w.len(), s.w.len());
        let worst = back.w.iter().zip(&s.w).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(worst <= 0.01 / 32767.0, "{worst}");
    }
}
