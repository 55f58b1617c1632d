//! Training the refinement cascade of [`sender::sdm`]: descriptors at
//! deliberately misplaced shapes, ridge regression onto the offset to the
//! truth, stage after stage. Offline only (`salam init-eval`).

use fap::schema::{FcpSet, NUM_FCP};
use sender::fit::Pyramid;
use sender::pdm::{Pdm, Similarity};
use sender::sdm::{Cascade, DIM, OUT, Stage, StageCfg, apply_update, describe, times};

/// One training example: which frame, the true shape and where the
/// refinement starts from.
#[derive(Debug, Clone, Copy)]
pub struct Example {
    /// Index into the pyramids passed to [`train_cascade`].
    pub frame: usize,
    /// Reference shape (pixels).
    pub truth: FcpSet,
    /// Start shape (pixels), e.g. the mean in the detector box, jittered.
    pub start: FcpSet,
}

/// Trains one stage per `cfgs` entry: descriptors at the examples'
/// current shapes, ridge regression (constant `lambda`, per example; the
/// bias is not shrunk) onto the face-frame offset to the truth, then
/// every example moved by its prediction before the next stage, so each
/// stage learns the errors the previous ones leave.
pub fn train_cascade(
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

    /// The next 64 bits (xorshift64*: the state stepped, then scrambled by
    /// a multiply; take the high bits, the low ones are weak).
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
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
        let pdm = crate::pdm::train_pdm(&shapes, 0.9);
        let t = Similarity::from_parts([80.0, 0.0], [120.0, 120.0]);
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
        let pyr = Pyramid::new(&sender::input::Frame { width: w, height: h, data });
        let mut rng = Rng::new(3);
        let iod = 80.0;
        let examples: Vec<Example> = (0..200)
            .map(|_| Example { frame: 0, truth, start: jitter(&truth, &mut rng, iod, [0.03, 0.03, 0.04]) })
            .collect();
        let cfgs = [StageCfg { step: 1.0 / 12.0, cell: 4 }, StageCfg { step: 1.0 / 16.0, cell: 4 }];
        let c = train_cascade(std::slice::from_ref(&pyr), &pdm, &examples, &cfgs, 1e-3, None);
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
}
