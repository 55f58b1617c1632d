//! Experiment (#15, dropped): does averaging the automatic fit with the fit
//! of the mirrored frame, mirrored back (test-time flip augmentation), bring
//! the frame-1 points closer to the reference on faces the model never saw?
//! The cascade's error on a new face is partly asymmetric (one side's points
//! pulled the way the training faces' were), and the mirror image shows the
//! same face with the sides swapped, so the mean of the two cancels what is
//! odd under mirroring — at twice the fit's cost.
//!
//! `salam init-eval --no-tracking --save-models DIR` writes each tuning
//! half's model; this scores the *other* half's clips with it, frame 1 and
//! the same 20 random frames `salam init-eval` uses, mean % IOD over the 29
//! FCPs (points a clip's `meta.json` marks unreliable left out):
//!
//! `cargo run --release -p sender --example mirror_fit -- DIR/half_A.json A ../shared/data`
//! (and `DIR/half_B.json B`). Measured 2026-12-20: real clips' frame-1
//! mean 2.16 → 2.13 (half B's clips) and 2.55 → 2.56 (half A's, st_aoc
//! 3.20 → 3.30); random frames 2.75 → 2.71 and 3.88 → 3.84. About 1 %, for
//! twice the fit's time: not shipped.

use fap::schema::{FcpSet, NUM_FCP, iod};
use sender::clips;
use sender::detect;
use sender::detect::FaceBox;
use sender::fit::{FaceModel, mirror_frame, mirror_points};
use sender::input::Frame;
use std::path::PathBuf;

fn error(p: &FcpSet, r: &FcpSet, unscored: &[usize]) -> f32 {
    let d = iod(r).max(1e-6);
    let e: Vec<f32> = (0..NUM_FCP)
        .filter(|i| !unscored.contains(&(i + 1)))
        .map(|i| 100.0 * (p[i][0] - r[i][0]).hypot(p[i][1] - r[i][1]) / d)
        .collect();
    e.iter().sum::<f32>() / e.len().max(1) as f32
}

/// The fit of `frame` averaged with the fit of its mirror image, mirrored back.
fn fit_mirrored(model: &FaceModel, frame: &Frame, b: &FaceBox) -> FcpSet {
    let w = frame.width;
    let mb = FaceBox { x: w as f32 - b.x - b.size, ..*b };
    let back = mirror_points(&model.fit(&mirror_frame(frame), &mb), w);
    let mut out = model.fit(frame, b);
    for (o, q) in out.iter_mut().zip(&back) {
        *o = [0.5 * (o[0] + q[0]), 0.5 * (o[1] + q[1])];
    }
    out
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 4 {
        return Err("usage: mirror_fit MODEL.json TRAINED_HALF(A|B) DATA".into());
    }
    let model = FaceModel::from_json(&std::fs::read_to_string(&a[1])?)?;
    let trained = a[2].chars().next().ok_or("trained half: A or B")?;
    println!("| clip | frame 1: fit | mirrored | 20 random: fit | mirrored |");
    println!("|---|---|---|---|---|");
    let (mut sums, mut n) = ([0f32; 4], 0);
    for (c, half) in clips::list(&PathBuf::from(&a[3]))? {
        if half == trained {
            continue;
        }
        let len = c.frames.len().min(c.reference.frames.len());
        let mut ks = vec![0];
        ks.extend(clips::random_frames(&c.name, len, 20));
        let mut e = [Vec::new(), Vec::new()];
        let mut first = [f32::NAN; 2];
        for (j, &k) in ks.iter().enumerate() {
            let Some(r) = c.reference.frames[k] else { continue };
            let frame = c.frame(k)?;
            let Ok(b) = detect::choose(&detect::detect(&frame), None) else { continue };
            let pair = [
                error(&model.fit(&frame, &b), &r, &c.reference.unscored),
                error(&fit_mirrored(&model, &frame, &b), &r, &c.reference.unscored),
            ];
            if j == 0 {
                first = pair;
            } else {
                e[0].push(pair[0]);
                e[1].push(pair[1]);
            }
        }
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len().max(1) as f32;
        let row = [first[0], first[1], mean(&e[0]), mean(&e[1])];
        let tag = if c.kind == "real" { " (real)" } else { "" };
        println!("| {}{tag} | {:.2} | {:.2} | {:.2} | {:.2} |", c.name, row[0], row[1], row[2], row[3]);
        if c.kind == "real" {
            for (s, v) in sums.iter_mut().zip(row) {
                *s += v;
            }
            n += 1;
        }
    }
    let m = |k: usize| sums[k] / n.max(1) as f32;
    println!("| real mean | {:.2} | {:.2} | {:.2} | {:.2} |", m(0), m(1), m(2), m(3));
    Ok(())
}
