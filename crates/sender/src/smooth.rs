//! Zero-phase temporal smoothing of a tracked clip, for file tracking only.
//!
//! A template tracker's estimate jitters from frame to frame by more than
//! the face moves: measured on the real clips, our frame-to-frame motion is
//! 1.7–1.9 % IOD per coordinate where the dlib reference's is 0.9–1.3, and
//! every extra jitter is something the codec pays bits to reproduce. A
//! causal filter lags real motion (measured: One-Euro and Kalman filters
//! raise NME by 0.1–0.4 % IOD on fast speech), but a file is tracked whole,
//! so each frame can be averaged with its neighbours on *both* sides:
//! `[1, 2, 1] / 4` keeps a constant-velocity motion exactly and halves a
//! one-frame jitter. Measured (`salam eval`), NME improves or stays within
//! 0.01 % IOD on all ten shared clips; the live sender, which cannot wait a
//! frame, does not use it.
//!
//! Motion is split as the codec splits it: the head similarity (fitted on
//! the rigid points, [`fap::mapping::NeutralModel::head`]) and each tracked
//! point's position relative to the head. Both are smoothed, then the
//! untracked points are derived again ([`fap::mapping::derive_untracked`]),
//! so the clip stays exactly what the decoder's synthesis assumes. Frame 1
//! (the neutral face, which the codec measures its model on) and the last
//! frame (which has no successor) are kept.

use fap::mapping::{NeutralModel, Similarity, derive_untracked};
use fap::schema::{FcpSet, NUM_FCP, Schema};

/// Head similarity and head-relative points of one frame.
struct Split {
    head: Similarity,
    local: [[f64; 2]; NUM_FCP],
}

fn split(model: &NeutralModel, f: &FcpSet) -> Split {
    let head = model.head(f);
    Split { head, local: model.head_relative(f, &head) }
}

/// The frame that head `h` and head-relative tracked points `local` give:
/// untracked points derived as the decoder derives them.
fn rebuild(model: &NeutralModel, h: &Similarity, local: &[[f64; 2]; NUM_FCP]) -> FcpSet {
    let neutral = &model.fcps;
    let mut canon = *neutral;
    for i in Schema::get().tracked_indices() {
        let p = model.frame.to_image(local[i]);
        canon[i] = [p[0] as f32, p[1] as f32];
    }
    derive_untracked(neutral, &mut canon);
    canon.map(|c| {
        let q = model.frame.to_image(h.apply(model.frame.to_face([f64::from(c[0]), f64::from(c[1])])));
        [q[0] as f32, q[1] as f32]
    })
}

/// `[1, 2, 1] / 4` of three values.
fn tap(a: f64, b: f64, c: f64) -> f64 {
    0.25 * a + 0.5 * b + 0.25 * c
}

/// Smooths `frames` in place (see the module docs). Clips shorter than
/// three frames are left alone.
pub fn zero_phase(frames: &mut [FcpSet]) {
    if frames.len() < 3 {
        return;
    }
    let model = NeutralModel::new(&frames[0]);
    let parts: Vec<Split> = frames.iter().map(|f| split(&model, f)).collect();
    // The last frame has no successor: averaging it with the past only
    // would make it lag, so it stays as tracked, like frame 1.
    for t in 1..parts.len() - 1 {
        let (a, b, c) = (&parts[t - 1], &parts[t], &parts[t + 1]);
        let (ha, hb, hc) = (&a.head, &b.head, &c.head);
        let h = Similarity::from_parts(
            [tap(ha.z[0], hb.z[0], hc.z[0]), tap(ha.z[1], hb.z[1], hc.z[1])],
            [tap(ha.target[0], hb.target[0], hc.target[0]), tap(ha.target[1], hb.target[1], hc.target[1])],
        );
        let local: [[f64; 2]; NUM_FCP] = std::array::from_fn(|i| {
            std::array::from_fn(|k| tap(a.local[i][k], b.local[i][k], c.local[i][k]))
        });
        let out = rebuild(&model, &h, &local);
        for (o, q) in frames[t].iter_mut().zip(out) {
            if q[0].is_finite() && q[1].is_finite() {
                *o = q;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fap::schema::fcp;

    fn neutral() -> FcpSet {
        std::array::from_fn(|i| {
            [200.0 + 9.0 * (i % 6) as f32 + 0.5 * i as f32, 150.0 + 11.0 * (i / 6) as f32]
        })
    }

    /// A clip whose head translates and whose upper lip moves at constant
    /// velocity; untracked points follow the rule the decoder uses.
    fn clip(n: usize, spike: Option<usize>) -> Vec<FcpSet> {
        let n0 = neutral();
        (0..n)
            .map(|t| {
                let mut c = n0;
                c[fcp(1)][1] += 0.4 * t as f32;
                if spike == Some(t) {
                    c[fcp(24)][1] += 4.0;
                }
                derive_untracked(&n0, &mut c);
                c.map(|p| [p[0] + 1.5 * t as f32, p[1] - 0.5 * t as f32])
            })
            .collect()
    }

    #[test]
    fn constant_velocity_is_kept_and_frame_one_untouched() {
        let orig = clip(30, None);
        let mut s = orig.clone();
        zero_phase(&mut s);
        assert_eq!(s[0], orig[0]);
        for t in 1..29 {
            for i in 0..NUM_FCP {
                for k in 0..2 {
                    assert!(
                        (s[t][i][k] - orig[t][i][k]).abs() < 1e-3,
                        "frame {t} point {i}: {:?} vs {:?}",
                        s[t][i],
                        orig[t][i]
                    );
                }
            }
        }
    }

    #[test]
    fn a_one_frame_jitter_is_halved_and_spread() {
        let orig = clip(20, Some(10));
        let mut s = orig.clone();
        zero_phase(&mut s);
        let clean = clip(20, None);
        let dy = |f: &[FcpSet], t: usize| f[t][fcp(24)][1] - clean[t][fcp(24)][1];
        assert!((dy(&s, 10) - 2.0).abs() < 0.01, "{}", dy(&s, 10));
        assert!((dy(&s, 9) - 1.0).abs() < 0.01 && (dy(&s, 11) - 1.0).abs() < 0.01);
        assert!(dy(&s, 8).abs() < 0.01 && dy(&s, 12).abs() < 0.01);
    }

    #[test]
    fn untracked_points_follow_the_decoders_rule() {
        let mut s = clip(12, Some(5));
        zero_phase(&mut s);
        let model = NeutralModel::new(&s[0]);
        for f in &s[1..] {
            // Undo the head, derive again: nothing may move.
            let p = split(&model, f);
            let back = rebuild(&model, &p.head, &p.local);
            for i in 0..NUM_FCP {
                assert!(
                    (back[i][0] - f[i][0]).abs() < 1e-2 && (back[i][1] - f[i][1]).abs() < 1e-2,
                    "point {i}"
                );
            }
        }
    }

    #[test]
    fn short_clips_are_left_alone() {
        let orig = clip(2, None);
        let mut s = orig.clone();
        zero_phase(&mut s);
        assert_eq!(s, orig);
    }
}
