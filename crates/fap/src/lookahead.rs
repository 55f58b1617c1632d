//! Whole-clip look-ahead for the file encoder: every channel's levels for
//! every frame, chosen by dynamic programming over the clip instead of
//! frame by frame.
//!
//! The live encoder ([`crate::codec::Encoder::push`]) must decide each frame
//! when it arrives, so it holds a channel until the input leaves a band and
//! cannot tell a one-frame tracker jitter from the start of a real move.
//! A file encoder sees the whole clip: for each channel it finds the level
//! path that minimises `Σ error + λ · Σ bits` (a Viterbi search over the
//! levels near the input, the bits from a fixed model of
//! [`crate::entropy::SymbolModel`]'s costs), under a hard bound on every
//! frame's error. The bitstream is the same; a decoder cannot tell.
//!
//! Channels are planned in the order the decoder reconstructs them: the
//! head similarity first, then pitch/yaw and the expression channels
//! measured against the *planned* (decoded) head, exactly as the live
//! encoder measures them against its decoded head.

use crate::codec::CodecHeader;
use crate::faps::{Group, channel};
use crate::mapping::Similarity;
use crate::quant::HEAD_DIV;
use crate::schema::FcpSet;

/// Settings of the look-ahead search (the defaults are what was measured
/// best on the shared clips; see `crates/fap/README.md`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LookaheadParams {
    /// Bits are worth this much error (in expression steps): larger codes
    /// fewer changes and spends more error. [`plan_for_error`] searches it.
    pub lambda: f64,
    /// Weight of a head channel's error relative to an expression
    /// channel's error of the same size in pixels.
    pub head_weight: f64,
    /// No frame's error on an expression channel exceeds this (steps).
    pub max_err: f64,
    /// No frame's error on a head channel exceeds this (head steps): keeps
    /// the points that only follow the head (eye corners, outline) close.
    pub max_err_head: f64,
    /// Candidate levels per frame: the nearest level ± this many.
    pub window: i32,
    /// What turning a group's "changed" flag on costs (bits), in the passes
    /// that line changes up within a group (a group left unchanged costs
    /// one cheap flag, whatever its size).
    pub group_flag_bits: f64,
    /// Such passes over the channels after the first, independent plan.
    pub passes: usize,
}

impl Default for LookaheadParams {
    fn default() -> Self {
        LookaheadParams {
            lambda: 0.1,
            head_weight: 2.0,
            max_err: 0.9,
            max_err_head: 1.2,
            window: 3,
            group_flag_bits: 1.5,
            passes: 1,
        }
    }
}

/// The mean coding error (tracked points, % IOD) the file encoder spends
/// at the default qscale; it scales with qscale, so a rate–distortion sweep
/// over qscale stays one.
pub const ERROR_AT_DEFAULT_QSCALE: f64 = 0.95;

/// The look-ahead encoder's mean-error budget at `qscale` (% IOD).
pub fn target_error(qscale: u16) -> f64 {
    ERROR_AT_DEFAULT_QSCALE * f64::from(qscale) / f64::from(crate::codec::Params::default().qscale)
}

/// The fixed cost model (bits) of a P-frame difference `d` in levels: what
/// [`crate::entropy::SymbolModel`] spends on a busy channel, roughly.
fn p_bits(d: i32) -> f64 {
    if d == 0 {
        return 0.35;
    }
    // Zero flag and sign, the unary class bits, the mantissa bits.
    let k = f64::from(31 - d.unsigned_abs().leading_zeros());
    3.2 + 0.8 * (k + 1.0) + k
}

/// The cost model of an I-frame's absolute level.
fn i_bits(l: i32) -> f64 {
    let m = l.unsigned_abs() + 1;
    2.0 + 2.0 * f64::from(31 - m.leading_zeros())
}

/// One channel's best level path for inputs `x` (channel units): a
/// Viterbi search over the `2·window + 1` levels nearest each frame's input.
/// `others[t]`, when given, says whether another channel of the group
/// changes at frame `t` (see [`LookaheadParams::group_flag_bits`]).
#[allow(clippy::too_many_arguments)]
fn path(
    x: &[f64],
    step: f64,
    irange: i32,
    prange: i32,
    weight: f64,
    max_err: f64,
    keyint: u32,
    p: &LookaheadParams,
    others: Option<&[bool]>,
) -> Vec<i32> {
    let gflag = p.group_flag_bits;
    const BIG: f64 = 1e9;
    let w = usize::try_from(p.window.max(0)).unwrap_or(0);
    let width = 2 * w + 1;
    let n = x.len();
    let mut cand = vec![0i32; n * width];
    let mut cost = vec![0f64; width];
    let mut next = vec![0f64; width];
    let mut back = vec![0u16; n * width];
    let keyint = keyint.max(1) as usize;
    for t in 0..n {
        let u = if x[t].is_finite() { x[t] / step } else { 0.0 };
        let q = u.round().clamp(-f64::from(irange), f64::from(irange)) as i32;
        for j in 0..width {
            let l = (q - w as i32 + j as i32).clamp(-irange, irange);
            cand[t * width + j] = l;
            let e = (u - f64::from(l)).abs();
            let local = weight * e + if e > max_err { BIG } else { 0.0 };
            if t == 0 || t % keyint == 0 {
                let (bj, bc) = argmin(&cost, t == 0);
                next[j] = bc + local + p.lambda * i_bits(l);
                back[t * width + j] = bj;
            } else {
                let mut best = (0u16, f64::INFINITY);
                for (jp, &c) in cost.iter().enumerate() {
                    let d = l - cand[(t - 1) * width + jp];
                    // Whether the group is coded this frame anyway (another
                    // member changes): then a zero costs its symbol and a
                    // change nothing more; else a zero costs nothing here
                    // and a change also turns the group flag on.
                    let bits = match others.map(|o| o[t]) {
                        None => p_bits(d),
                        Some(true) => p_bits(d),
                        Some(false) => {
                            if d == 0 {
                                0.0
                            } else {
                                p_bits(d) + gflag
                            }
                        }
                    };
                    let c = c + if d.abs() > prange { BIG } else { p.lambda * bits };
                    if c < best.1 {
                        best = (jp as u16, c);
                    }
                }
                next[j] = best.1 + local;
                back[t * width + j] = best.0;
            }
        }
        std::mem::swap(&mut cost, &mut next);
    }
    let mut out = vec![0i32; n];
    if n == 0 {
        return out;
    }
    let (mut j, _) = argmin(&cost, false);
    for t in (0..n).rev() {
        out[t] = cand[t * width + usize::from(j)];
        j = back[t * width + usize::from(j)];
    }
    out
}

fn argmin(c: &[f64], first: bool) -> (u16, f64) {
    if first {
        return (0, 0.0);
    }
    c.iter().enumerate().fold((0u16, f64::INFINITY), |b, (i, &v)| if v < b.1 { (i as u16, v) } else { b })
}

/// The accumulated (absolute) level of every channel, coding order, for
/// every frame of `frames`, with I-frames every `keyint` frames from frame 0.
pub fn plan(header: &CodecHeader, frames: &[FcpSet], keyint: u32, p: &LookaheadParams) -> Vec<Vec<i32>> {
    let model = &header.model;
    let chans = &header.channels;
    let n = chans.len();
    let mut levels = vec![vec![0i32; n]; frames.len()];
    let spec = |k: usize| {
        let c = channel(chans[k].fap);
        (
            f64::from(chans[k].step.max(1)),
            c.map_or(0, |c| i32::from(c.irange)),
            c.map_or(0, |c| i32::from(c.prange)),
        )
    };
    let pos = |f: u8| chans.iter().position(|c| c.fap == f);
    // Head similarity: roll, scale, tx, ty from the exact head fit.
    let head_idx = [pos(50), pos(71), pos(69), pos(70)];
    let hf: Vec<[f64; 4]> = frames.iter().map(|f| model.head(f).to_faps(&model.fapu)).collect();
    let hw = p.head_weight / HEAD_DIV;
    for (j, idx) in head_idx.iter().enumerate() {
        if let Some(k) = *idx {
            let (step, ir, pr) = spec(k);
            let x: Vec<f64> = hf.iter().map(|h| h[j]).collect();
            for (t, l) in path(&x, step, ir, pr, hw, p.max_err_head, keyint, p, None).into_iter().enumerate()
            {
                levels[t][k] = l;
            }
        }
    }
    // Everything else against the planned head.
    let dq = |k: usize, l: i32| crate::quant::dequantize(l, chans[k].step);
    let values: Vec<crate::mapping::FapValues> = frames
        .iter()
        .enumerate()
        .map(|(t, f)| {
            let h = |i: usize| head_idx[i].map_or(0, |k| dq(k, levels[t][k]));
            let pose = Similarity::from_faps(h(0), h(1), h(2), h(3), &model.fapu);
            model.analyse(f, &pose)
        })
        .collect();
    for k in 0..n {
        if head_idx.contains(&Some(k)) {
            continue;
        }
        let (step, ir, pr) = spec(k);
        let fap = usize::from(chans[k].fap);
        let head = channel(chans[k].fap).is_some_and(|c| c.group == Group::Head);
        let (w, me) = if head { (hw, p.max_err_head) } else { (1.0, p.max_err) };
        let x: Vec<f64> = values.iter().map(|v| v[fap]).collect();
        for (t, l) in path(&x, step, ir, pr, w, me, keyint, p, None).into_iter().enumerate() {
            levels[t][k] = l;
        }
    }
    let passes = p.passes;
    let group_of = |k: usize| channel(chans[k].fap).map_or(Group::Head, |c| c.group);
    for _ in 0..passes {
        for k in 0..n {
            if head_idx.contains(&Some(k)) {
                continue;
            }
            let g = group_of(k);
            let others: Vec<bool> = (0..frames.len())
                .map(|t| {
                    t > 0 && (0..n).any(|m| m != k && group_of(m) == g && levels[t][m] != levels[t - 1][m])
                })
                .collect();
            let (step, ir, pr) = spec(k);
            let fap = usize::from(chans[k].fap);
            let head = g == Group::Head;
            let (w, me) = if head { (hw, p.max_err_head) } else { (1.0, p.max_err) };
            let x: Vec<f64> = values.iter().map(|v| v[fap]).collect();
            for (t, l) in path(&x, step, ir, pr, w, me, keyint, p, Some(&others)).into_iter().enumerate() {
                levels[t][k] = l;
            }
        }
    }
    levels
}

/// The FCPs a decoder reconstructs from accumulated levels.
pub fn reconstruct(header: &CodecHeader, levels: &[Vec<i32>]) -> Vec<FcpSet> {
    levels
        .iter()
        .map(|lv| {
            let mut f = crate::faps::FapFrame::default();
            for (k, c) in header.channels.iter().enumerate() {
                f.set(c.fap, crate::quant::dequantize(lv.get(k).copied().unwrap_or(0), c.step));
            }
            f.fill_derived();
            header.model.faps_to_fcps(&f)
        })
        .collect()
}

/// [`plan`] with the λ (found by bisection) whose mean coding error on the
/// tracked points is closest below `target` (% IOD); returns the levels and λ.
pub fn plan_for_error(
    header: &CodecHeader,
    frames: &[FcpSet],
    keyint: u32,
    target: f64,
    p: &LookaheadParams,
) -> (Vec<Vec<i32>>, f64) {
    let err = |lv: &[Vec<i32>]| crate::codec::coding_error(frames, &reconstruct(header, lv))[0];
    let (mut lo, mut hi) = (1e-3f64.ln(), 4f64.ln());
    let mut best = {
        let lp = LookaheadParams { lambda: lo.exp(), ..*p };
        (plan(header, frames, keyint, &lp), lo.exp())
    };
    for _ in 0..14 {
        let mid = 0.5 * (lo + hi);
        let lp = LookaheadParams { lambda: mid.exp(), ..*p };
        let lv = plan(header, frames, keyint, &lp);
        if err(&lv) <= target {
            best = (lv, mid.exp());
            lo = mid;
        } else {
            hi = mid;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{Params, coding_error, decode_packets, encode_clip};
    use crate::faps::channel;
    use crate::mapping::derive_untracked;
    use crate::schema::fcp;

    /// A talking face with tracker-like jitter: the head sways, the jaw
    /// opens and closes, brows rise, and every tracked point jitters.
    fn clip() -> Vec<FcpSet> {
        let n0: FcpSet =
            crate::Tracks::from_json(include_str!("../../../data/sample/speech_salam/fcp_gt.json"))
                .unwrap()
                .frames[0];
        let mut seed = 9u64;
        let mut jitter = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 1.6
        };
        (0..200)
            .map(|t| {
                let tf = t as f32;
                let mut c = n0;
                c[fcp(2)][1] += 6.0 * (tf * 0.3).sin().max(0.0);
                c[fcp(1)][1] -= 1.0 * (tf * 0.3).sin().max(0.0);
                for id in [10, 11, 28, 29] {
                    c[fcp(id)][1] -= 3.0 * (tf * 0.05).sin().max(0.0);
                }
                for &i in crate::schema::Schema::get().tracked_indices().iter() {
                    c[i][0] += jitter();
                    c[i][1] += jitter();
                }
                derive_untracked(&n0, &mut c);
                let (dx, dy) = (4.0 * (tf * 0.07).sin(), 2.0 * (tf * 0.05).cos() - 2.0);
                c.map(|p| [p[0] + dx, p[1] + dy])
            })
            .collect()
    }

    #[test]
    fn planned_error_is_what_the_decoder_shows_and_within_the_budget() {
        let frames = clip();
        let params = Params::default();
        let (pk, _) = encode_clip(&params, &frames, None, 25.0, (0, 0), None, true);
        let (h, dec) = decode_packets(&pk).unwrap();
        let header = crate::codec::CodecHeader::from_stream(&h).unwrap();
        let planned = plan_for_error(
            &header,
            &frames,
            params.keyint,
            target_error(params.qscale),
            &LookaheadParams::default(),
        )
        .0;
        let rec = reconstruct(&header, &planned);
        let dec: Vec<FcpSet> = dec.iter().map(|d| d.fcps).collect();
        assert_eq!(rec, dec, "the planner's reconstruction is the decoder's");
        let [mean, max, _, _] = coding_error(&frames, &dec);
        assert!(mean <= target_error(params.qscale) + 1e-9, "mean {mean}");
        assert!(max <= 3.0, "max {max}");
    }

    #[test]
    fn plans_stay_inside_the_channel_ranges() {
        let frames = clip();
        let params = Params::default();
        let (pk, _) = encode_clip(&params, &frames, None, 25.0, (0, 0), None, false);
        let Some(crate::packet::Packet::Header(h)) = pk.first() else { panic!("no header") };
        let header = crate::codec::CodecHeader::from_stream(h).unwrap();
        for lambda in [0.01, 0.3, 3.0] {
            let lv = plan(&header, &frames, 50, &LookaheadParams { lambda, ..LookaheadParams::default() });
            for (t, f) in lv.iter().enumerate() {
                for (k, c) in header.channels.iter().enumerate() {
                    let ch = channel(c.fap).unwrap();
                    assert!(f[k].unsigned_abs() <= u32::from(ch.irange));
                    if t % 50 != 0 {
                        assert!((f[k] - lv[t - 1][k]).unsigned_abs() <= u32::from(ch.prange));
                    }
                }
            }
        }
    }

    #[test]
    fn look_ahead_codes_a_jittery_clip_in_far_fewer_bits_within_the_budget() {
        let frames = clip();
        let params = Params::default();
        let run = |la: bool| {
            let (pk, st) = encode_clip(&params, &frames, None, 25.0, (0, 0), None, la);
            let dec: Vec<FcpSet> = decode_packets(&pk).unwrap().1.iter().map(|d| d.fcps).collect();
            (st.payload_bytes, coding_error(&frames, &dec)[0])
        };
        let (live_bytes, live_err) = run(false);
        let (la_bytes, la_err) = run(true);
        eprintln!("live {live_bytes} B at {live_err:.3} % IOD, look-ahead {la_bytes} B at {la_err:.3}");
        assert!(la_bytes * 10 <= live_bytes * 6, "look-ahead {la_bytes} B vs live {live_bytes} B");
        assert!(la_err <= target_error(params.qscale) + 1e-9, "{la_err}");
    }
}
