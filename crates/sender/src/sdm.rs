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
const OUT: usize = 2 * NUM_FCP;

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
const DIM: usize = NUM_FCP * PER_POINT + 1;

/// Gradient-orientation histograms around every point of `shape` (pixels):
/// for point `i`, a `(CELLS·cell + 2)²` grid spaced `cfg.step` in the face's
/// frame `t`, central differences, magnitude split between the two nearest
/// of [`BINS`] directions, summed per cell, then normalised per point
/// (SIFT-style: unit length, clipped at 0.2, unit length again) so contrast
/// and lighting level drop out. Ends with a constant 1 (the bias).
fn describe(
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
fn apply_update(shape: &FcpSet, t: &Similarity, d: &[f32]) -> FcpSet {
    let inv = t.inverse();
    let mut out = *shape;
    for (i, q) in out.iter_mut().enumerate() {
        let c = inv.apply(*q);
        *q = t.apply([c[0] + d[2 * i], c[1] + d[2 * i + 1]]);
    }
    out
}

/// `x · W` for a row vector `x` and row-major `W` with [`OUT`] columns.
fn times(x: &[f32], w: &[f32]) -> [f32; OUT] {
    let mut d = [0.0f32; OUT];
    for (&xi, row) in x.iter().zip(w.chunks_exact(OUT)) {
        if xi != 0.0 {
            d.iter_mut().zip(row).for_each(|(o, r)| *o += xi * r);
        }
    }
    d
}

/// One training example: which frame, the true shape and where the
/// refinement starts from.
#[derive(Debug, Clone, Copy)]
pub struct Example {
    /// Index into the pyramids passed to [`Cascade::train`].
    pub frame: usize,
    /// Reference shape (pixels).
    pub truth: FcpSet,
    /// Start shape (pixels), e.g. the mean in the detector box, jittered.
    pub start: FcpSet,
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

    fn constrain(&self, pdm: &Pdm, s: FcpSet) -> FcpSet {
        match self.project {
            Some(l) => pdm.fit(&s, &[1.0; NUM_FCP], l).0,
            None => s,
        }
    }

    /// Trains one stage per `cfgs` entry: descriptors at the examples'
    /// current shapes, ridge regression (constant `lambda`, per example; the
    /// bias is not shrunk) onto the face-frame offset to the truth, then
    /// every example moved by its prediction before the next stage, so each
    /// stage learns the errors the previous ones leave.
    pub fn train(
        pyrs: &[Pyramid],
        pdm: &Pdm,
        examples: &[Example],
        cfgs: &[StageCfg],
        lambda: f32,
        project: Option<f32>,
    ) -> Cascade {
        let mean = &pdm.mean;
        let out = Cascade { stages: Vec::new(), project, starts: 1 };
        let mut cur: Vec<FcpSet> = examples.iter().map(|e| e.start).collect();
        let mut stages = Vec::new();
        let (mut x, mut buf) = (Vec::new(), Vec::new());
        for cfg in cfgs {
            let mut xs: Vec<f32> = Vec::with_capacity(examples.len() * DIM);
            let mut ys: Vec<f32> = Vec::with_capacity(examples.len() * OUT);
            let mut ts = Vec::with_capacity(examples.len());
            for (e, s) in examples.iter().zip(&cur) {
                let t = Similarity::fit(mean, s, &[1.0; NUM_FCP]);
                describe(&pyrs[e.frame], &t, s, cfg, &mut x, &mut buf);
                xs.extend_from_slice(&x);
                let inv = t.inverse();
                for (p, q) in s.iter().zip(&e.truth) {
                    let (a, b) = (inv.apply(*p), inv.apply(*q));
                    ys.extend_from_slice(&[b[0] - a[0], b[1] - a[1]]);
                }
                ts.push(t);
            }
            let w = ridge(&xs, &ys, examples.len(), lambda);
            for ((s, t), xi) in cur.iter_mut().zip(&ts).zip(xs.chunks_exact(DIM)) {
                *s = out.constrain(pdm, apply_update(s, t, &times(xi, &w)));
            }
            stages.push(Stage { cfg: *cfg, w });
        }
        Cascade { stages, project, starts: 1 }
    }
}

/// Ridge regression `Y ≈ X W` for `n` rows of [`DIM`] features (last one
/// the constant) and [`OUT`] targets: the normal equations in f64 with
/// `n·lambda` added to every diagonal entry but the bias's, solved by
/// Cholesky. Returns `W` row-major, `DIM × OUT`.
fn ridge(xs: &[f32], ys: &[f32], n: usize, lambda: f32) -> Vec<f32> {
    let mut a = vec![0.0f64; DIM * DIM];
    let mut b = vec![0.0f64; DIM * OUT];
    let mut xr = vec![0.0f64; DIM];
    for (x, y) in xs.chunks_exact(DIM).zip(ys.chunks_exact(OUT)) {
        xr.iter_mut().zip(x).for_each(|(o, &v)| *o = f64::from(v));
        for i in 0..DIM {
            let xi = xr[i];
            if xi == 0.0 {
                continue;
            }
            let row = &mut a[i * DIM..i * DIM + DIM];
            // Upper triangle only; mirrored below.
            for (r, &xj) in row[i..].iter_mut().zip(&xr[i..]) {
                *r += xi * xj;
            }
            let br = &mut b[i * OUT..i * OUT + OUT];
            br.iter_mut().zip(y).for_each(|(o, &v)| *o += xi * f64::from(v));
        }
    }
    for i in 0..DIM {
        for j in 0..i {
            a[i * DIM + j] = a[j * DIM + i];
        }
        if i + 1 < DIM {
            a[i * DIM + i] += n as f64 * f64::from(lambda);
        }
    }
    // A tiny jitter keeps the factorisation defined when a feature never fires.
    for i in 0..DIM {
        a[i * DIM + i] += 1e-9 * n as f64;
    }
    cholesky_solve(&mut a, &mut b, DIM, OUT);
    b.iter().map(|&v| v as f32).collect()
}

/// Solves `A X = B` in place for symmetric positive definite `A` (`n × n`,
/// row-major; overwritten by its factor) and `B` (`n × m`, overwritten by X).
fn cholesky_solve(a: &mut [f64], b: &mut [f64], n: usize, m: usize) {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        let d = d.max(1e-300).sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    // L y = b, then Lᵀ x = y, for every column at once.
    let sub = |b: &mut [f64], i: usize, k: usize, l: f64| {
        if l != 0.0 {
            for c in 0..m {
                b[i * m + c] -= l * b[k * m + c];
            }
        }
    };
    for i in 0..n {
        (0..i).for_each(|k| sub(b, i, k, a[i * n + k]));
        let d = a[i * n + i];
        b[i * m..i * m + m].iter_mut().for_each(|v| *v /= d);
    }
    for i in (0..n).rev() {
        (i + 1..n).for_each(|k| sub(b, i, k, a[k * n + i]));
        let d = a[i * n + i];
        b[i * m..i * m + m].iter_mut().for_each(|v| *v /= d);
    }
}

/// A small deterministic generator (xorshift64*), so training starts are
/// the same every run.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// Seeded generator (a zero seed is replaced).
    pub fn new(seed: u64) -> Rng {
        Rng(seed.max(1))
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f32 {
        let u = self.uniform().max(1e-7);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
    }
}

/// `shape` moved by a random similarity about its centre: scale
/// `exp(N(0, sd_scale))`, rotation `N(0, sd_rot)` radians, translation
/// `N(0, sd_shift)` IOD per axis (`iod` pixels), the spread of detector
/// boxes around real faces.
pub fn jitter(shape: &FcpSet, rng: &mut Rng, iod: f32, sd: [f32; 3]) -> FcpSet {
    let n = NUM_FCP as f32;
    let c = shape.iter().fold([0.0, 0.0], |c, q| [c[0] + q[0] / n, c[1] + q[1] / n]);
    let s = (sd[0] * rng.normal()).exp();
    let r = sd[1] * rng.normal();
    let (tx, ty) = (sd[2] * iod * rng.normal(), sd[2] * iod * rng.normal());
    let (a, b) = (s * r.cos(), s * r.sin());
    shape.map(|q| {
        let (x, y) = (q[0] - c[0], q[1] - c[1]);
        [c[0] + a * x - b * y + tx, c[1] + b * x + a * y + ty]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_a_small_system() {
        // A = [[4, 2], [2, 3]], x = [1, -2] → b = [0, -4].
        let mut a = vec![4.0, 2.0, 2.0, 3.0];
        let mut b = vec![0.0, -4.0];
        cholesky_solve(&mut a, &mut b, 2, 1);
        assert!((b[0] - 1.0).abs() < 1e-12 && (b[1] + 2.0).abs() < 1e-12, "{b:?}");
    }

    #[test]
    fn ridge_recovers_a_linear_map() {
        let mut rng = Rng::new(7);
        let n = 3 * DIM;
        let truth: Vec<f32> = (0..DIM * OUT).map(|_| rng.normal()).collect();
        let mut xs = Vec::with_capacity(n * DIM);
        for _ in 0..n {
            let mut x: Vec<f32> = (0..DIM - 1).map(|_| rng.normal()).collect();
            x.push(1.0);
            xs.extend(x);
        }
        let ys: Vec<f32> = xs.chunks_exact(DIM).flat_map(|x| times(x, &truth)).collect();
        let w = ridge(&xs, &ys, n, 0.0);
        let worst = w.iter().zip(&truth).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        assert!(worst < 1e-2, "{worst}");
    }

    /// A drawn "face" (a dark blob at every point) and a cascade trained on
    /// misplaced copies of its shape: refining a new misplacement must
    /// bring the points most of the way back.
    #[test]
    fn a_trained_cascade_moves_points_back() {
        let mut mean = [[0.0f32; 2]; NUM_FCP];
        for (i, q) in mean.iter_mut().enumerate() {
            let a = i as f32 * 2.4;
            *q = [0.9 * a.cos() * (0.3 + 0.02 * i as f32), 0.9 * a.sin() * (0.3 + 0.025 * i as f32)];
        }
        let shapes: Vec<FcpSet> =
            (0..3).map(|k| mean.map(|q| [q[0] * (1.0 + 0.01 * k as f32), q[1]])).collect();
        let pdm = Pdm::train(&shapes, 0.9);
        let t = Similarity { a: 80.0, b: 0.0, tx: 120.0, ty: 120.0 };
        let truth = pdm.mean.iter().map(|&q| t.apply(q)).collect::<Vec<_>>();
        let truth: FcpSet = truth.try_into().unwrap();
        let (w, h) = (240, 240);
        let mut data = vec![200.0f32; w * h];
        for (k, v) in data.iter_mut().enumerate() {
            let (x, y) = ((k % w) as f32, (k / w) as f32);
            for p in &truth {
                *v -= 150.0 * (-((x - p[0]).powi(2) + (y - p[1]).powi(2)) / 8.0).exp();
            }
        }
        let pyr = Pyramid::new(&crate::input::Frame { width: w, height: h, data });
        let mut rng = Rng::new(3);
        let iod = 80.0;
        let examples: Vec<Example> = (0..200)
            .map(|_| Example { frame: 0, truth, start: jitter(&truth, &mut rng, iod, [0.03, 0.03, 0.04]) })
            .collect();
        let cfgs = [StageCfg { step: 1.0 / 12.0, cell: 4 }, StageCfg { step: 1.0 / 16.0, cell: 4 }];
        let c = Cascade::train(std::slice::from_ref(&pyr), &pdm, &examples, &cfgs, 1e-3, None);
        let err = |s: &FcpSet| {
            s.iter().zip(&truth).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).sum::<f32>() / 29.0
        };
        let start = jitter(&truth, &mut Rng::new(99), iod, [0.03, 0.03, 0.04]);
        let out = c.refine(&pyr, &pdm, &start, 2);
        assert!(err(&out) < 0.5 * err(&start), "start {} px, refined {} px", err(&start), err(&out));
        // The one-pass trace is every prefix's refinement, bit for bit.
        let trace = c.refine_trace(&pyr, &pdm, &start);
        assert_eq!(trace.len(), cfgs.len() + 1);
        for (k, s) in trace.iter().enumerate() {
            assert_eq!(*s, c.refine(&pyr, &pdm, &start, k), "after {k} stages");
        }
        let back: Cascade = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert!(back.check().is_ok());
    }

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
