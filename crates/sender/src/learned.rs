//! The tracker's learned correction: a short cascade of the same
//! regressors as the automatic start's refinement ([`crate::sdm`]), run
//! every frame from the template tracker's own shape.
//!
//! Templates from frame 1 know only frame 1's appearance. When the mouth
//! takes a shape frame 1 never showed — a broad smile stretches the corners
//! out and up, the upper lip rides onto the teeth — every template still
//! matches best near its neutral place and the points stay inside the
//! smile. A regressor trained on many faces (the London Set's 99 smiles
//! started from each person's own neutral shape, and the training clips'
//! frames started from what the template tracker really reported there)
//! has seen where such corners go from how the lips, teeth and cheeks look
//! around them. It moves only the points it was chosen for
//! ([`TrackModel::points`]); the others keep the templates' sub-pixel
//! precision. Trained by `salam track-train`; shipped as
//! `crates/sender/track_model.json`.

use crate::fit::Pyramid;
use crate::input::Frame;
use crate::pdm::Pdm;
use crate::sdm::Cascade;
use fap::schema::{FcpSet, NUM_FCP, Point};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, OnceLock};

/// The shipped model (`salam track-train --write-model`).
const BUILTIN: &str = include_str!("../track_model.json");

/// Margin (IOD) of the crop [`TrackModel::correct`] reads around the
/// points: the first stage's patch reaches `(2·4 + 2) / 2 / 16` = 0.31 IOD
/// past a point; the rest is room for the move.
const CROP: f32 = 0.6;

/// A correction cascade and which FCPs it may move.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TrackModel {
    /// The mean shape the stages' face frame is fitted to (centred, IOD 1):
    /// its own copy, so retraining the start model does not tilt this
    /// cascade's frame.
    pub mean: Vec<Point>,
    /// The regressors, applied in order from the tracked shape.
    pub cascade: Cascade,
    /// FCP ids (1-based) whose corrected position replaces the tracked one.
    pub points: Vec<usize>,
    /// Moves under this (IOD) are left to the templates, and from it to
    /// twice it the correction fades in: a regressor is a few tenths of a
    /// percent noisier than a template on a point that template follows,
    /// and only the large misses are worth its noise. Chosen on one half of
    /// the clips, reported on the other (`salam track-train`).
    #[serde(default)]
    pub gate: f32,
}

/// Why a track model file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum TrackModelError {
    /// Not JSON of the model's layout.
    #[error("track model: {0}")]
    Json(#[from] serde_json::Error),
    /// Sizes or ids that do not fit.
    #[error("track model: {0}")]
    Invalid(String),
}

impl TrackModel {
    /// Reads and checks a model.
    pub fn from_json(text: &str) -> Result<TrackModel, TrackModelError> {
        let m: TrackModel = serde_json::from_str(text)?;
        if m.mean.len() != NUM_FCP {
            return Err(TrackModelError::Invalid(format!("mean has {} points, not {NUM_FCP}", m.mean.len())));
        }
        if let Some(&id) = m.points.iter().find(|&&id| id == 0 || id > NUM_FCP) {
            return Err(TrackModelError::Invalid(format!("point id {id} is not an FCP (1..={NUM_FCP})")));
        }
        m.cascade.check().map_err(TrackModelError::Invalid)?;
        Ok(m)
    }

    /// The model as JSON (what `--write-model` writes).
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }

    /// The shipped model, parsed once.
    pub fn builtin() -> Arc<TrackModel> {
        static M: OnceLock<Arc<TrackModel>> = OnceLock::new();
        M.get_or_init(|| {
            Arc::new(
                TrackModel::from_json(BUILTIN).expect("the shipped track_model.json is checked by a test"),
            )
        })
        .clone()
    }

    /// A shape model with only the mean: all the cascade needs for its frames.
    pub fn pdm(&self) -> Pdm {
        Pdm { mean: self.mean.clone(), modes: Vec::new(), variances: Vec::new() }
    }

    /// `shape` (tracked on `frame`, pixels) with [`TrackModel::points`] moved
    /// where the cascade puts them.
    pub fn correct(&self, frame: &Frame, shape: &FcpSet) -> FcpSet {
        // Only the face is read: the pyramid of a crop around the points
        // (the stages look at most a third of an IOD past a point) costs a
        // fraction of the whole frame's.
        let d = fap::schema::iod(shape).max(1.0);
        let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
        for q in shape.iter().filter(|q| q[0].is_finite() && q[1].is_finite()) {
            for i in 0..2 {
                (lo[i], hi[i]) = (lo[i].min(q[i]), hi[i].max(q[i]));
            }
        }
        if lo[0] > hi[0] {
            return *shape;
        }
        let clamp = |v: f32, n: usize| (v.max(0.0) as usize).min(n);
        // A multiple of 8 keeps every pyramid level's pixel grid where the
        // whole frame's is, so the crop reads the same values.
        let (x0, y0) =
            (clamp(lo[0] - CROP * d, frame.width) & !7, clamp(lo[1] - CROP * d, frame.height) & !7);
        let (x1, y1) =
            (clamp(hi[0] + CROP * d + 1.0, frame.width), clamp(hi[1] + CROP * d + 1.0, frame.height));
        let (w, h) = (x1.saturating_sub(x0), y1.saturating_sub(y0));
        let Some(crop) = Frame::new(
            w,
            h,
            (y0..y1)
                .flat_map(|y| frame.data[y * frame.width + x0..y * frame.width + x1].iter().copied())
                .collect(),
        ) else {
            return *shape;
        };
        let (ox, oy) = (x0 as f32, y0 as f32);
        let local = shape.map(|q| [q[0] - ox, q[1] - oy]);
        self.correct_on(&Pyramid::new(&crop), &local).map(|q| [q[0] + ox, q[1] + oy])
    }

    /// [`TrackModel::correct`] on a pyramid built already (training reuses one per frame).
    pub fn correct_on(&self, pyr: &Pyramid, shape: &FcpSet) -> FcpSet {
        let all = self.cascade.refine(pyr, &self.pdm(), shape, usize::MAX);
        let d = fap::schema::iod(shape).max(1.0);
        let mut out = *shape;
        for &id in &self.points {
            let (p, q) = (shape[id - 1], all[id - 1]);
            let moved = (q[0] - p[0]).hypot(q[1] - p[1]) / d;
            let w = if self.gate > 0.0 { ((moved - self.gate) / self.gate).clamp(0.0, 1.0) } else { 1.0 };
            out[id - 1] = [p[0] + w * (q[0] - p[0]), p[1] + w * (q[1] - p[1])];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_model_loads_and_bad_models_are_named() {
        let m = TrackModel::builtin();
        assert!(!m.cascade.stages.is_empty() && !m.points.is_empty() && m.gate > 0.0);
        let mut bad = (*m).clone();
        bad.points.push(30);
        let e = TrackModel::from_json(&bad.to_json()).unwrap_err().to_string();
        assert!(e.starts_with("track model: point id 30"), "{e}");
        let mut bad = (*m).clone();
        bad.mean.pop();
        assert!(TrackModel::from_json(&bad.to_json()).unwrap_err().to_string().contains("mean has 28"));
        assert!(TrackModel::from_json("{}").unwrap_err().to_string().starts_with("track model: "));
    }

    #[test]
    fn only_the_chosen_points_move_and_small_moves_are_left_alone() {
        let m = TrackModel::builtin();
        // A textured frame and the model's mean shape placed on it.
        let frame = Frame::new(
            240,
            240,
            (0..240 * 240)
                .map(|i| 128.0 + 60.0 * ((i % 240) as f32 * 0.3).sin() * ((i / 240) as f32 * 0.2).cos())
                .collect(),
        )
        .unwrap();
        let shape: FcpSet =
            std::array::from_fn(|i| [120.0 + 80.0 * m.mean[i][0], 120.0 + 80.0 * m.mean[i][1]]);
        let out = m.correct(&frame, &shape);
        for i in 0..NUM_FCP {
            if !m.points.contains(&(i + 1)) {
                assert_eq!(out[i], shape[i], "point {} is not the correction's", i + 1);
            }
        }
        // With the gate as wide as the face, nothing moves.
        let wide = TrackModel { gate: 10.0, ..(*m).clone() };
        assert_eq!(wide.correct(&frame, &shape), shape);
    }
}
