//! Automatic FCP initialisation: detector box → mean shape → local search of
//! every point → shape model, repeated coarse to fine (an active shape model
//! fit, Cootes et al. 1995, with correlation templates as the appearance),
//! then a learned cascade of regressors ([`crate::sdm`]) that corrects the
//! template fit's result.
//!
//! The model ([`FaceModel`]) holds where the 29 points sit inside a
//! SeetaFace box on average, the 29-point [`Pdm`], one mean patch per
//! point and level, and the cascade, all trained from reference shapes on frames
//! (`train::face::train_face_model`; `salam init-eval` trains on one half of the clips
//! and reports on the other). Patches are sampled in the face's own frame
//! (the similarity of the current fit), so scale and roll do not change
//! them.

use crate::detect::{self, DetectError, FaceBox};
use crate::input::Frame;
use crate::pdm::{Pdm, Similarity};
use crate::sdm::Cascade;
use fap::schema::{FcpSet, NUM_FCP};
use serde::{Deserialize, Serialize};

/// The shipped model, trained on every shared clip (`salam init-eval --write-model`).
const DEFAULT_MODEL: &str = include_str!("../face_model.json");

/// One search level: patch and search sizes in model units (IOD = 1).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Level {
    /// Sample spacing (IOD units).
    pub step: f32,
    /// Template half-size in samples.
    pub half: usize,
    /// Search radius in samples.
    pub radius: usize,
    /// Search-and-fit rounds at this level.
    pub rounds: usize,
    /// Match gradient magnitude instead of intensity (edges are shared by
    /// faces whose shading differs).
    #[serde(default)]
    pub grad: bool,
}

/// Coarse to fine: the box places the mean within ~0.1 IOD, the coarse
/// level finds features within ±0.2 IOD, the finer ones settle them
/// (measured with `salam init-eval --levels …`: a third, 1/96-IOD level took
/// the tuning halves' mean error from 3.3/3.5 to 3.0/3.2 % IOD; a bigger
/// template or a 1/16 level did not help).
pub const LEVELS: [Level; 3] = [
    Level { step: 1.0 / 24.0, half: 5, radius: 5, rounds: 3, grad: false },
    Level { step: 1.0 / 48.0, half: 5, radius: 3, rounds: 2, grad: false },
    Level { step: 1.0 / 96.0, half: 5, radius: 2, rounds: 2, grad: false },
];

/// Everything the fit needs, serialisable so a trained model ships as JSON.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct FaceModel {
    /// Mean position of each point relative to a detector box: `(p − (x, y)) / size`.
    pub in_box: Vec<[f32; 2]>,
    /// The shape model.
    pub pdm: Pdm,
    /// Search levels, coarse first.
    pub levels: Vec<Level>,
    /// `templates[level][point]`: zero-mean, unit-norm mean patch, row-major.
    pub templates: Vec<Vec<Vec<f32>>>,
    /// The shape model's ridge constant (IOD²), chosen on a tuning half.
    pub lambda: f32,
    /// The discriminative refinement run after the template fit (none: the
    /// template fit's shape is the answer).
    #[serde(default)]
    pub refine: Option<Cascade>,
    /// Where the refinement starts: the template fit's result (`false`) or
    /// the mean shape placed in the box (`true`, skipping the template fit).
    #[serde(default)]
    pub refine_from_box: bool,
}

/// Why a model file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// Not JSON of the model's layout.
    #[error("face model: {0}")]
    Json(#[from] serde_json::Error),
    /// Sizes that do not fit together.
    #[error("face model: {0}")]
    Invalid(String),
}

/// Luma pyramid: level `l` is `2^l` times smaller (box filter), so a patch
/// whose samples are several pixels apart is read from a level where they
/// are about one apart and does not alias. Public so a trainer can build
/// one per training frame once and reuse it over every stage.
pub struct Pyramid(Vec<Frame>);

impl Pyramid {
    /// Up to four levels, each half the previous one's size.
    pub fn new(f: &Frame) -> Pyramid {
        let mut v = vec![f.clone()];
        while v.len() < 4 && v[v.len() - 1].width >= 32 && v[v.len() - 1].height >= 32 {
            let mut h = Frame { width: 0, height: 0, data: Vec::new() };
            v[v.len() - 1].half_into(&mut h);
            v.push(h);
        }
        Pyramid(v)
    }

    /// The `n×n` grid of [`Pyramid::sample_raw`] at level `l`'s step, or
    /// with `grad` its gradient magnitude (central differences on a grid one
    /// sample larger each side). Public for the trainer (`train::face`),
    /// which cuts the mean patches the same way the fit reads them.
    pub fn feature(
        &self,
        t: &Similarity,
        c: [f32; 2],
        l: &Level,
        n: usize,
        out: &mut Vec<f32>,
        tmp: &mut Vec<f32>,
    ) {
        if !l.grad {
            return self.sample_raw(t, c, l.step, n, out);
        }
        let g = n + 2;
        self.sample_raw(t, c, l.step, g, tmp);
        out.clear();
        for y in 1..=n {
            for x in 1..=n {
                let dx = tmp[y * g + x + 1] - tmp[y * g + x - 1];
                let dy = tmp[(y + 1) * g + x] - tmp[(y - 1) * g + x];
                out.push(dx.hypot(dy));
            }
        }
    }

    /// Samples an `n×n` grid centred on model point `c` with spacing `step`
    /// (model units) through `t`, from the level where a step is ≥ 1 px.
    pub fn sample_raw(&self, t: &Similarity, c: [f32; 2], step: f32, n: usize, out: &mut Vec<f32>) {
        let px = t.scale() * step;
        let mut l = 0;
        while l + 1 < self.0.len() && px / (1 << (l + 1)) as f32 >= 1.0 {
            l += 1;
        }
        let f = &self.0[l];
        let k = (1 << l) as f32;
        // Level-l pixel i covers full pixels k·i .. k·i + k − 1: centre k·i + (k − 1)/2.
        let off = (k - 1.0) / 2.0;
        let h = (n as f32 - 1.0) / 2.0;
        out.clear();
        for r in 0..n {
            for col in 0..n {
                let q = t.apply([c[0] + (col as f32 - h) * step, c[1] + (r as f32 - h) * step]);
                out.push(f.bilinear((q[0] - off) / k, (q[1] - off) / k));
            }
        }
    }
}

/// Zero mean, unit norm (a flat patch stays all zero and matches nothing);
/// the trainer normalises its mean patches with it too.
pub fn normalise(p: &mut [f32]) {
    let n = p.len() as f32;
    let m = p.iter().sum::<f32>() / n;
    p.iter_mut().for_each(|v| *v -= m);
    let s = p.iter().map(|v| v * v).sum::<f32>().sqrt();
    if s > 1e-6 {
        p.iter_mut().for_each(|v| *v /= s);
    }
}

/// Best offset of `tpl` (side `m`) inside `region` (side `m + 2r`) by
/// normalised cross-correlation: (dx, dy) in samples, sub-sample by a
/// parabola through the peak's neighbours, and the peak's correlation.
fn best_match(region: &[f32], tpl: &[f32], m: usize, r: usize) -> (f32, f32, f32) {
    let side = m + 2 * r;
    let w = 2 * r + 1;
    let mut score = vec![-1.0f32; w * w];
    let n = (m * m) as f32;
    for oy in 0..w {
        for ox in 0..w {
            let (mut s, mut s2, mut st) = (0.0f32, 0.0f32, 0.0f32);
            for y in 0..m {
                let row = &region[(oy + y) * side + ox..(oy + y) * side + ox + m];
                for (v, t) in row.iter().zip(&tpl[y * m..y * m + m]) {
                    s += v;
                    s2 += v * v;
                    st += v * t;
                }
            }
            // The template has zero mean, so Σ(v − v̄)t = Σ v t.
            let var = s2 - s * s / n;
            score[oy * w + ox] = if var > 1e-6 { st / var.sqrt() } else { -1.0 };
        }
    }
    let (k, &best) = score.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).unwrap_or((0, &-1.0));
    let (bx, by) = (k % w, k / w);
    let para = |a: f32, b: f32, c: f32| {
        let d = a - 2.0 * b + c;
        if d < -1e-6 { (0.5 * (a - c) / d).clamp(-0.5, 0.5) } else { 0.0 }
    };
    let sx = if bx > 0 && bx + 1 < w { para(score[k - 1], best, score[k + 1]) } else { 0.0 };
    let sy = if by > 0 && by + 1 < w { para(score[k - w], best, score[k + w]) } else { 0.0 };
    (bx as f32 + sx - r as f32, by as f32 + sy - r as f32, best)
}

impl FaceModel {
    /// The model shipped with the binary.
    pub fn builtin() -> FaceModel {
        // A compile-time constant; failing to parse it is a build defect the
        // unit tests catch.
        FaceModel::from_json(DEFAULT_MODEL).expect("shipped face model is valid")
    }

    /// Parses and checks a model file.
    pub fn from_json(text: &str) -> Result<FaceModel, ModelError> {
        let m: FaceModel = serde_json::from_str(text)?;
        let bad = |s: &str| Err(ModelError::Invalid(s.into()));
        if m.in_box.len() != NUM_FCP || m.pdm.mean.len() != NUM_FCP {
            return bad("in_box and pdm.mean need 29 points");
        }
        if m.pdm.modes.len() != m.pdm.variances.len() || m.pdm.modes.iter().any(|v| v.len() != 2 * NUM_FCP) {
            return bad("pdm modes need 58 coordinates and one variance each");
        }
        if m.templates.len() != m.levels.len() {
            return bad("one template set per level");
        }
        for (l, t) in m.levels.iter().zip(&m.templates) {
            let side = 2 * l.half + 1;
            if t.len() != NUM_FCP || t.iter().any(|p| p.len() != side * side) || l.step <= 0.0 {
                return bad("templates: 29 per level, (2·half+1)² values each");
            }
        }
        if let Some(c) = &m.refine {
            c.check().map_err(ModelError::Invalid)?;
        }
        Ok(m)
    }

    /// The model as JSON.
    pub fn to_json(&self) -> String {
        // Plain numbers and vectors: serialising cannot fail.
        serde_json::to_string(self).unwrap_or_default()
    }

    /// The mean shape placed in a detector box (the fit's start).
    pub fn place(&self, b: &FaceBox) -> FcpSet {
        let mut p = [[0.0; 2]; NUM_FCP];
        for (o, q) in p.iter_mut().zip(&self.in_box) {
            *o = [b.x + q[0] * b.size, b.y + q[1] * b.size];
        }
        p
    }

    /// Fits the 29 FCPs to the face in box `b` of `frame`: the template
    /// fit, then the refinement when the model has one.
    pub fn fit(&self, frame: &Frame, b: &FaceBox) -> FcpSet {
        self.fit_stages(frame, b, usize::MAX)
    }

    /// [`FaceModel::fit`] with at most `stages` refinement stages (for
    /// choosing how many to ship).
    pub fn fit_stages(&self, frame: &Frame, b: &FaceBox, stages: usize) -> FcpSet {
        let pyr = Pyramid::new(frame);
        match &self.refine {
            Some(c) => c.refine(&pyr, &self.pdm, &self.refine_start(&pyr, b), stages),
            None => self.fit_templates(&pyr, b),
        }
    }

    /// [`FaceModel::fit_stages`] for every number of stages `0..=n` at
    /// once: element `k` is the fit after `k` refinement stages (one
    /// element, the template fit, without a cascade).
    pub fn fit_trace(&self, frame: &Frame, b: &FaceBox) -> Vec<FcpSet> {
        let pyr = Pyramid::new(frame);
        match &self.refine {
            Some(c) => {
                let start = self.refine_start(&pyr, b);
                if c.starts <= 1 {
                    c.refine_trace(&pyr, &self.pdm, &start)
                } else {
                    (0..=c.stages.len()).map(|k| c.refine(&pyr, &self.pdm, &start, k)).collect()
                }
            }
            None => vec![self.fit_templates(&pyr, b)],
        }
    }

    /// Where the refinement cascade starts ([`FaceModel::refine_from_box`]).
    fn refine_start(&self, pyr: &Pyramid, b: &FaceBox) -> FcpSet {
        if self.refine_from_box { self.place(b) } else { self.fit_templates(pyr, b) }
    }

    /// The template (active shape model) fit alone.
    pub fn fit_templates(&self, pyr: &Pyramid, b: &FaceBox) -> FcpSet {
        let (mut shape, _) = self.pdm.fit(&self.place(b), &[1.0; NUM_FCP], self.lambda);
        let (mut region, mut tmp) = (Vec::new(), Vec::new());
        for (l, tpls) in self.levels.iter().zip(&self.templates) {
            let m = 2 * l.half + 1;
            for _ in 0..l.rounds {
                let t = Similarity::fit(&self.pdm.mean, &shape, &[1.0; NUM_FCP]);
                let inv = t.inverse();
                let mut target = shape;
                let mut w = [0.0f32; NUM_FCP];
                for i in 0..NUM_FCP {
                    let c = inv.apply(shape[i]);
                    pyr.feature(&t, c, l, m + 2 * l.radius, &mut region, &mut tmp);
                    let (dx, dy, score) = best_match(&region, &tpls[i], m, l.radius);
                    target[i] = t.apply([c[0] + dx * l.step, c[1] + dy * l.step]);
                    w[i] = score.max(0.0).powi(2);
                }
                shape = self.pdm.fit(&target, &w, self.lambda).0;
            }
        }
        shape
    }
}

/// Detects the face (the only one, or the `pick`-th from the left) and fits
/// the 29 FCPs to it: the whole automatic initialisation of one frame.
pub fn init_frame(model: &FaceModel, frame: &Frame, pick: Option<usize>) -> Result<FcpSet, DetectError> {
    let faces = detect::detect(frame);
    let b = detect::choose(&faces, pick)?;
    Ok(model.fit(frame, &b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_model_loads_and_bad_models_are_named() {
        let m = FaceModel::builtin();
        assert_eq!(m.templates.len(), m.levels.len());
        let mut bad = m.clone();
        bad.templates[0].pop();
        let e = FaceModel::from_json(&bad.to_json()).unwrap_err().to_string();
        assert!(e.starts_with("face model: templates"), "{e}");
        assert!(FaceModel::from_json("{}").unwrap_err().to_string().starts_with("face model: "));
        let mut bad = m.clone();
        bad.refine.as_mut().expect("the shipped model refines").stages[3].w.truncate(100);
        let e = FaceModel::from_json(&bad.to_json()).unwrap_err().to_string();
        assert!(e.starts_with("face model: refine stage 3: "), "{e}");
        let mut bad = m.clone();
        bad.refine.as_mut().expect("the shipped model refines").stages[1].cfg.cell = 0;
        let e = FaceModel::from_json(&bad.to_json()).unwrap_err().to_string();
        assert!(e.starts_with("face model: refine stage 1: cell 0"), "{e}");
    }

    #[test]
    fn match_finds_a_shifted_template() {
        let (m, r) = (5, 3);
        let side = m + 2 * r;
        let region: Vec<f32> =
            (0..side * side).map(|i| ((i as f32 * 12.9898).sin() * 437.585).fract()).collect();
        let (ox, oy) = (4, 1);
        let mut tpl: Vec<f32> = (0..m * m).map(|i| region[(oy + i / m) * side + ox + i % m]).collect();
        normalise(&mut tpl);
        let (dx, dy, s) = best_match(&region, &tpl, m, r);
        assert!((dx - 1.0).abs() <= 0.5 && (dy + 2.0).abs() <= 0.5 && s > 0.99, "{dx} {dy} {s}");
    }
}
