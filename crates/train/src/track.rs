//! Training the tracker's learned correction ([`sender::learned`]): which
//! starts the cascade learns to move from, on which faces.
//!
//! The correction runs from the template tracker's own shape, so it must
//! learn the template tracker's errors, not a detector's. Two sources:
//! - the London Set's pairs: each smile started from the same person's
//!   neutral shape (aligned on the eyes and nose), and each neutral face from
//!   the smile — the change a frame-1 template cannot follow — plus each
//!   photo started from its own shape, slightly moved, so that right points
//!   learn to stay;
//! - the training clips' frames, started from what the template tracker
//!   reported there.

use crate::face::Sample;
use crate::sdm::{Example, Rng, jitter, train_cascade};
use fap::schema::{FcpSet, NUM_FCP, iod};
use sender::fit::Pyramid;
use sender::learned::TrackModel;
use sender::pdm::Similarity;
use sender::sdm::StageCfg;

/// FCPs a smile or an open mouth does not move (eye corners, nose bridge):
/// what one shape is aligned to another by.
const RIGID: [usize; 5] = [8, 9, 21, 26, 27];

/// `from` moved by the similarity that best puts its [`RIGID`] points on `to`'s.
pub fn align(from: &FcpSet, to: &FcpSet) -> FcpSet {
    let mut w = [0.0f32; NUM_FCP];
    RIGID.iter().for_each(|&id| w[id - 1] = 1.0);
    let t = Similarity::fit(from, to, &w);
    from.map(|q| t.apply(q))
}

/// Small moves of a right shape, so the cascade learns to leave it: log-scale,
/// rotation (rad), shift (IOD) standard deviations.
const STAY: [f32; 3] = [0.01, 0.01, 0.01];

/// What the training sees: frames (as pyramids) and examples on them.
#[derive(Default)]
pub struct TrackSet {
    /// One pyramid per training frame.
    pub pyrs: Vec<Pyramid>,
    /// Starts and truths on them.
    pub examples: Vec<Example>,
}

impl TrackSet {
    /// Adds one frame; returns its index.
    pub fn frame(&mut self, s: &Sample) -> usize {
        self.pyrs.push(Pyramid::new(&s.frame));
        self.pyrs.len() - 1
    }

    /// A London pair (the same person neutral and smiling): each started from
    /// the other's aligned shape, and from its own, moved a little.
    pub fn add_pair(&mut self, neutral: &Sample, smiling: &Sample, rng: &mut Rng) {
        for (a, b) in [(neutral, smiling), (smiling, neutral)] {
            let f = self.frame(b);
            let truth = b.points;
            let d = iod(&truth);
            let start = align(&a.points, &truth);
            self.examples.push(Example { frame: f, truth, start: jitter(&start, rng, d, STAY) });
            self.examples.push(Example { frame: f, truth, start: jitter(&truth, rng, d, STAY) });
        }
    }

    /// A photo started from its own shape with each of `ids` moved on its
    /// own by `N(0, sd)` IOD per axis: a lip caught on the teeth, a corner
    /// left inside the smile — single points off, not the whole face.
    pub fn add_moved(&mut self, s: &Sample, ids: &[usize], sd: f32, rng: &mut Rng) {
        let f = self.frame(s);
        let d = iod(&s.points);
        let mut start = jitter(&s.points, rng, d, STAY);
        for &id in ids {
            start[id - 1][0] += sd * d * rng.normal();
            start[id - 1][1] += sd * d * rng.normal();
        }
        self.examples.push(Example { frame: f, truth: s.points, start });
    }

    /// A clip frame with the template tracker's shape on it.
    pub fn add_tracked(&mut self, s: &Sample, tracked: &FcpSet, rng: &mut Rng) {
        let f = self.frame(s);
        let d = iod(&s.points);
        self.examples.push(Example { frame: f, truth: s.points, start: *tracked });
        self.examples.push(Example { frame: f, truth: s.points, start: jitter(tracked, rng, d, STAY) });
    }

    /// Trains the correction: `stages` from the tracked shapes, moving `points`.
    pub fn train(
        &self,
        mean: &[fap::schema::Point],
        stages: &[StageCfg],
        lambda: f32,
        points: &[usize],
    ) -> TrackModel {
        let pdm = sender::pdm::Pdm { mean: mean.to_vec(), modes: Vec::new(), variances: Vec::new() };
        let cascade = train_cascade(&self.pyrs, &pdm, &self.examples, stages, lambda, None);
        TrackModel { mean: mean.to_vec(), cascade, points: points.to_vec(), gate: 0.0 }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn align_puts_a_moved_shape_back_on_its_rigid_points() {
        let mut a = [[0.0f32; 2]; NUM_FCP];
        for (i, q) in a.iter_mut().enumerate() {
            *q = [100.0 + 7.0 * i as f32, 50.0 + ((i * 13) % 29) as f32 * 3.0];
        }
        // `b` is `a` scaled, turned and shifted, with its mouth moved.
        let (c, s) = (1.2 * 0.1f32.cos(), 1.2 * 0.1f32.sin());
        let mut b = a.map(|q| [c * q[0] - s * q[1] + 5.0, s * q[0] + c * q[1] - 3.0]);
        b[2][0] += 9.0;
        let m = align(&a, &b);
        for id in RIGID {
            let (p, q) = (m[id - 1], b[id - 1]);
            assert!((p[0] - q[0]).abs() < 1e-2 && (p[1] - q[1]).abs() < 1e-2, "{id}: {p:?} {q:?}");
        }
        assert!((m[2][0] - b[2][0]).abs() > 8.0, "the mouth is not a rigid point");
    }
}
