//! Experiment (#15, dropped): can the refinement cascade, run on every
//! frame from the tracked points, remove the offset a tracker started from
//! the automatic fit keeps for the whole clip?
//!
//! Prints, for one clip, the mean NME (13 tracked points, % IOD) of
//! * `track`: the default tracker from `INIT`;
//! * `cascade`: the face model's cascade on every frame, started from the
//!   tracked points (a per-frame detector);
//! * `fused`: the tracked points plus a running estimate (exponential, 30
//!   frames) of the cascade's offset from them, kept in frame 1's face
//!   frame (a complementary filter: the tracker's motion, the detector's place).
//!
//! Use a model that never saw the clip: `salam init-eval --no-tracking
//! --save-models DIR --save-inits INITS` writes both halves' models, then
//! `cargo run --release -p sender --example detector_fusion -- DIR/half_B.json
//! ../shared/data/real/st_aoc INITS/st_aoc.json` (st_aoc is in half A).
//! Measured 2026-12-20 (bench/TRACKING.md): the fused points lost to
//! tracking alone on 5 of the 7 real clips.

use fap::schema::{FcpSet, NUM_FCP};
use sender::fit::{FaceModel, Pyramid};
use sender::input::FrameSource;
use sender::pdm::Similarity;
use std::path::PathBuf;

/// Frames over which the offset estimate settles.
const TAU: f32 = 30.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 4 {
        return Err("usage: detector_fusion MODEL.json SEQ INIT.json".into());
    }
    let model = FaceModel::from_json(&std::fs::read_to_string(&a[1])?)?;
    let cascade = model.refine.as_ref().ok_or("the model has no refinement cascade")?;
    let seq = PathBuf::from(&a[2]);
    let reference = sender::eval::load_reference(&seq)?.ok_or("the clip has no reference")?;
    let opts = sender::TrackOptions { init: Some(PathBuf::from(&a[3])), ..Default::default() };
    let tracked = sender::track_sequence(&seq, &opts, &mut |_, _| {})?.frames;
    let mut detected: Vec<FcpSet> = Vec::with_capacity(tracked.len());
    for (f, p) in FrameSource::open(&seq)?.zip(&tracked) {
        detected.push(cascade.refine(&Pyramid::new(&f?), &model.pdm, p, usize::MAX));
    }
    let first = tracked[0];
    let mut offset = [[0f32; 2]; NUM_FCP];
    let fused: Vec<FcpSet> = tracked
        .iter()
        .zip(&detected)
        .enumerate()
        .map(|(k, (t, d))| {
            // Frame 1's face frame → this frame's, so head motion does not
            // turn the offset.
            let s = Similarity::fit(&first, t, &[1.0; NUM_FCP]);
            let inv = s.inverse();
            let gain = if k == 0 { 1.0 } else { 1.0 / TAU };
            let mut out = *t;
            for i in 0..NUM_FCP {
                let (ct, cd) = (inv.apply(t[i]), inv.apply(d[i]));
                for j in 0..2 {
                    offset[i][j] += gain * ((cd[j] - ct[j]) - offset[i][j]);
                }
                out[i] = s.apply([ct[0] + offset[i][0], ct[1] + offset[i][1]]);
            }
            out
        })
        .collect();
    for (name, p) in [("track", &tracked), ("cascade", &detected), ("fused", &fused)] {
        let s = sender::eval::score(p, &reference);
        println!(
            "{name:8} mean NME {:.2} % IOD, frames over 10 %: {:.1} %",
            s.mean_nme,
            100.0 * s.failure_frac
        );
    }
    Ok(())
}
