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

/// Settings of the look-ahead search (the defaults are what measured best
/// on the shared clips; the numbers are in the README's Coding section).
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
    /// Candidate levels per frame: the nearest level ± this many (with
    /// `max_err` < 1 step only two can be chosen anyway).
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
            window: 1,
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

/// Where a window of frames sits in the stream: what the fixed-lag live
/// planner knows that a whole clip does not need.
#[derive(Debug, Clone, Copy, Default)]
struct Origin {
    /// Frame number of the window's first frame (I-frames fall where it is a multiple of keyint).
    offset: usize,
}

/// One channel's best level path for inputs `x` (channel units): a
/// Viterbi search over the `2·window + 1` levels nearest each frame's input.
/// `others[t]`, when given, says whether another channel of the group
/// changes at frame `t` (see [`LookaheadParams::group_flag_bits`]).
/// `prev`, when given, is the level of the frame before `x[0]` (already
/// sent): the first frame then pays for its change from it.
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
    prev: Option<i32>,
    origin: Origin,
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
            let intra = (origin.offset + t).is_multiple_of(keyint);
            if let (0, Some(pl), false) = (t, prev, intra) {
                let d = l - pl;
                next[j] = local + if d.abs() > prange { BIG } else { p.lambda * p_bits(d) };
                back[j] = 0;
            } else if t == 0 || intra {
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
                    let coded_anyway = others.and_then(|o| o.get(t).copied()).unwrap_or(true);
                    let bits = match (coded_anyway, d) {
                        (true, _) => p_bits(d),
                        (false, 0) => 0.0,
                        (false, _) => p_bits(d) + gflag,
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

/// What [`plan`] needs that does not depend on λ, computed once per clip.
struct Clip<'a> {
    header: &'a CodecHeader,
    frames: &'a [FcpSet],
    keyint: u32,
    origin: Origin,
    /// The levels of the frame before `frames[0]`, when already sent.
    prev: Option<&'a [i32]>,
    /// (step, irange, prange, group) per channel, coding order.
    spec: Vec<(f64, i32, i32, Group)>,
    head_idx: [Option<usize>; 4],
    /// Exact head channels (roll, scale, tx, ty) per frame.
    hf: Vec<[f64; 4]>,
}

impl<'a> Clip<'a> {
    fn new(header: &'a CodecHeader, frames: &'a [FcpSet], keyint: u32) -> Self {
        let chans = &header.channels;
        let spec = chans
            .iter()
            .map(|c| {
                let ch = channel(c.fap);
                (
                    f64::from(c.step.max(1)),
                    ch.map_or(0, |c| i32::from(c.irange)),
                    ch.map_or(0, |c| i32::from(c.prange)),
                    ch.map_or(Group::Head, |c| c.group),
                )
            })
            .collect();
        let pos = |f: u8| chans.iter().position(|c| c.fap == f);
        let model = &header.model;
        let hf = frames.iter().map(|f| model.head(f).to_faps(&model.fapu)).collect();
        Clip {
            header,
            frames,
            keyint,
            origin: Origin::default(),
            prev: None,
            spec,
            head_idx: [pos(50), pos(71), pos(69), pos(70)],
            hf,
        }
    }

    fn plan(&self, p: &LookaheadParams) -> Vec<Vec<i32>> {
        let model = &self.header.model;
        let chans = &self.header.channels;
        let (n, nt) = (chans.len(), self.frames.len());
        let mut levels = vec![vec![0i32; n]; nt];
        let hw = p.head_weight / HEAD_DIV;
        let weight =
            |k: usize| if self.spec[k].3 == Group::Head { (hw, p.max_err_head) } else { (1.0, p.max_err) };
        let run = |k: usize, x: &[f64], levels: &mut Vec<Vec<i32>>, others: Option<&[bool]>| {
            let (step, ir, pr, _) = self.spec[k];
            let (w, me) = weight(k);
            let prev = self.prev.and_then(|v| v.get(k).copied());
            for (t, l) in path(x, step, ir, pr, w, me, self.keyint, p, others, prev, self.origin)
                .into_iter()
                .enumerate()
            {
                levels[t][k] = l;
            }
        };
        // Head similarity first, from the exact head fit.
        for (j, idx) in self.head_idx.iter().enumerate() {
            if let Some(k) = *idx {
                let x: Vec<f64> = self.hf.iter().map(|h| h[j]).collect();
                run(k, &x, &mut levels, None);
            }
        }
        // Everything else against the planned (decoded) head.
        let values: Vec<crate::mapping::FapValues> = self
            .frames
            .iter()
            .zip(&levels)
            .map(|(f, lv)| {
                let h =
                    |i: usize| self.head_idx[i].map_or(0, |k| crate::quant::dequantize(lv[k], chans[k].step));
                model.analyse(f, &Similarity::from_faps(h(0), h(1), h(2), h(3), &model.fapu))
            })
            .collect();
        let input = |k: usize| -> Vec<f64> { values.iter().map(|v| v[usize::from(chans[k].fap)]).collect() };
        let rest: Vec<usize> = (0..n).filter(|k| !self.head_idx.contains(&Some(*k))).collect();
        for &k in &rest {
            run(k, &input(k), &mut levels, None);
        }
        // Line changes up within groups: how many channels of each group
        // change at each frame, kept current as channels are re-planned.
        let changed = |lv: &[Vec<i32>], k: usize, t: usize| t > 0 && lv[t][k] != lv[t - 1][k];
        let mut count = vec![[0u16; crate::faps::NUM_GROUPS]; nt];
        for (t, c) in count.iter_mut().enumerate() {
            for k in 0..n {
                c[self.spec[k].3 as usize] += u16::from(changed(&levels, k, t));
            }
        }
        for _ in 0..p.passes {
            for &k in &rest {
                let g = self.spec[k].3 as usize;
                let others: Vec<bool> =
                    (0..nt).map(|t| count[t][g] > u16::from(changed(&levels, k, t))).collect();
                for (t, c) in count.iter_mut().enumerate() {
                    c[g] -= u16::from(changed(&levels, k, t));
                }
                run(k, &input(k), &mut levels, Some(&others));
                for (t, c) in count.iter_mut().enumerate() {
                    c[g] += u16::from(changed(&levels, k, t));
                }
            }
        }
        levels
    }
}

/// The accumulated (absolute) level of every channel, coding order, for
/// every frame of `frames`, with I-frames every `keyint` frames from frame 0.
pub fn plan(header: &CodecHeader, frames: &[FcpSet], keyint: u32, p: &LookaheadParams) -> Vec<Vec<i32>> {
    Clip::new(header, frames, keyint).plan(p)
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

/// Where [`plan_for_error`] starts on busy clips (the real clips land at
/// 0.13–0.8).
pub const LAMBDA_TYPICAL: f64 = 0.2;
/// [`plan_for_error`] stops this close below the error target (% IOD).
pub const ERROR_TOLERANCE: f64 = 0.005;

/// The λ range [`plan_for_error`] searches.
pub const LAMBDA_RANGE: (f64, f64) = (0.02, 2.0);

/// [`plan`] with the λ (found by bisection) whose mean coding error on the
/// tracked points is closest below `target` (% IOD); returns the levels and λ.
pub fn plan_for_error(
    header: &CodecHeader,
    frames: &[FcpSet],
    keyint: u32,
    target: f64,
    p: &LookaheadParams,
) -> (Vec<Vec<i32>>, f64) {
    let clip = Clip::new(header, frames, keyint);
    let err = |lv: &[Vec<i32>]| crate::codec::coding_error(frames, &reconstruct(header, lv))[0];
    // λ between these covers everything from "follow every jitter" to
    // "hold as long as the per-frame bound allows". Calm clips stay within
    // the budget even at the top (one plan); for busy ones the error falls
    // with λ, and regula falsi (Illinois) on ln λ finds the largest λ within
    // the budget in a few plans.
    let f = |lambda: f64| {
        let lv = clip.plan(&LookaheadParams { lambda, ..*p });
        let e = err(&lv) - target;
        (lv, e)
    };
    let (top, ft) = f(LAMBDA_RANGE.1);
    if ft <= 0.0 {
        return (top, LAMBDA_RANGE.1);
    }
    let (mut b, mut fb) = (LAMBDA_RANGE.1.ln(), ft);
    let (mut a, mut lv) = (LAMBDA_TYPICAL.ln(), None);
    let mut fa = f64::NAN;
    for lambda in [LAMBDA_TYPICAL, LAMBDA_RANGE.0] {
        let (l, e) = f(lambda);
        if e <= 0.0 {
            (a, fa, lv) = (lambda.ln(), e, Some(l));
            break;
        }
        (b, fb) = (lambda.ln(), e);
    }
    let Some(mut best) = lv.map(|l| (l, a.exp())) else {
        // Not reachable: the smallest λ comes closest.
        let (l, _) = f(LAMBDA_RANGE.0);
        return (l, LAMBDA_RANGE.0);
    };
    let mut side = 0;
    for _ in 0..8 {
        if fa > -ERROR_TOLERANCE || (b - a) < 0.02 {
            break;
        }
        let c = (b - fb * (b - a) / (fb - fa)).clamp(a + 0.1 * (b - a), b - 0.1 * (b - a));
        let (l, e) = f(c.exp());
        if e <= 0.0 {
            best = (l, c.exp());
            (a, fa) = (c, e);
            if side == -1 {
                fb *= 0.5;
            }
            side = -1;
        } else {
            (b, fb) = (c, e);
            if side == 1 {
                fa *= 0.5;
            }
            side = 1;
        }
    }
    best
}

/// The live encoder's look-ahead: [`plan`] over a sliding window of the
/// current frame and the `lag` frames after it, from the levels already
/// sent. A frame's levels are final once `lag` more frames have arrived, so
/// the call pays `lag` frames of latency for telling jitter from motion.
/// No clip-wide λ search is possible; λ follows the running mean error
/// toward `target` instead.
#[derive(Debug, Clone)]
pub struct FixedLag {
    header: CodecHeader,
    keyint: u32,
    lag: usize,
    target: f64,
    params: LookaheadParams,
    window: std::collections::VecDeque<FcpSet>,
    prev: Option<Vec<i32>>,
    /// Frame number of `window[0]`.
    next: usize,
    err: f64,
}

/// How fast [`FixedLag`]'s running error follows the frames (per frame).
const ERR_RATE: f64 = 1.0 / 25.0;

impl FixedLag {
    /// A planner for the stream `header` describes (I-frames every `keyint`
    /// frames from frame 0), deciding each frame `lag` frames late, holding
    /// the mean tracked-point error near `target` (% IOD).
    pub fn new(header: &CodecHeader, keyint: u32, lag: usize, target: f64) -> Self {
        FixedLag {
            header: header.clone(),
            keyint: keyint.max(1),
            lag,
            target,
            params: LookaheadParams { lambda: LAMBDA_TYPICAL, ..LookaheadParams::default() },
            window: std::collections::VecDeque::with_capacity(lag + 1),
            prev: None,
            next: 0,
            err: target,
        }
    }

    /// The look-ahead in frames.
    pub fn lag(&self) -> usize {
        self.lag
    }

    /// Adds the next frame; returns the accumulated levels of the frame
    /// `lag` frames back once they are decided.
    pub fn push(&mut self, frame: &FcpSet) -> Option<Vec<i32>> {
        self.window.push_back(*frame);
        (self.window.len() > self.lag).then(|| self.decide())
    }

    /// Decides the frames still waiting (the end of a stream).
    pub fn flush(&mut self) -> Vec<Vec<i32>> {
        let mut out = Vec::with_capacity(self.window.len());
        while !self.window.is_empty() {
            out.push(self.decide());
        }
        out
    }

    fn decide(&mut self) -> Vec<i32> {
        let frames: Vec<FcpSet> = self.window.iter().copied().collect();
        let mut clip = Clip::new(&self.header, &frames, self.keyint);
        clip.origin = Origin { offset: self.next };
        clip.prev = self.prev.as_deref();
        let levels = clip.plan(&self.params).swap_remove(0);
        let Some(first) = self.window.pop_front() else { return levels };
        let e =
            crate::codec::coding_error(&[first], &reconstruct(&self.header, std::slice::from_ref(&levels)))
                [0];
        if e.is_finite() {
            self.err += ERR_RATE * (e - self.err);
        }
        // Spend the error budget where the face is busy: more λ (fewer
        // changes) while under it, less when over.
        let f = if self.err > self.target { 0.93 } else { 1.03 };
        self.params.lambda = (self.params.lambda * f).clamp(LAMBDA_RANGE.0, LAMBDA_RANGE.1);
        self.next += 1;
        self.prev = Some(levels.clone());
        levels
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clip::{Planner, encode_clip};
    use crate::codec::{Params, coding_error, decode_packets};
    use crate::faps::channel;
    use crate::mapping::derive_untracked;
    use crate::schema::fcp;

    /// A talking face with tracker-like jitter: the head sways, the jaw
    /// opens and closes, brows rise, and every tracked point jitters.
    fn clip() -> Vec<FcpSet> {
        let n0: FcpSet = crate::sample()[0];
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
        let (pk, _) = encode_clip(&params, &frames, None, 25.0, (0, 0), None, Planner::File);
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
        let (pk, _) = encode_clip(&params, &frames, None, 25.0, (0, 0), None, Planner::Hold);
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
            let (pk, st) = encode_clip(
                &params,
                &frames,
                None,
                25.0,
                (0, 0),
                None,
                if la { Planner::File } else { Planner::Hold },
            );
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
