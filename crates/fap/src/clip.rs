//! Coding a stream with a chosen planner: the level above both encoders.
//! [`crate::codec::Encoder`] writes the bitstream and can decide each frame
//! itself (the hold band); [`crate::lookahead`] plans levels over the whole
//! clip (the file encoder) or over a few frames of look-ahead (the live
//! one), and feeds them through the same encoder — the bitstream is the
//! same, and neither module needs the other.

use crate::codec::{Encoder, EncoderStats, Params};
use crate::lookahead::FixedLag;
use crate::packet::{Packet, keyframe_packets};
use crate::schema::{FcpSet, NUM_FCP};
use std::collections::VecDeque;

/// Keyframe images go into packets of at most this many bytes: small
/// enough that frame packets interleave with them on a slow link.
pub const KEYFRAME_PIECE: usize = 1024;

/// The live encoder's default look-ahead, as latency (`--latency-frames`
/// defaults to the frames in it: 3 at 30 fps, 2 at 25). From the measured
/// table in the README (Coding → live look-ahead): the first N at which
/// every clip's payload is ≤ 1.0 kbit/s, and no more than 100 ms.
pub const DEFAULT_LATENCY_MS: f64 = 100.0;

/// The default look-ahead in frames at `fps`.
pub fn default_latency_frames(fps: f64) -> usize {
    let fps = if fps.is_finite() && fps > 0.0 { fps } else { 25.0 };
    (DEFAULT_LATENCY_MS * fps / 1000.0 + 1e-9).floor() as usize
}

/// The mean tracked-point error (% IOD) the live look-ahead aims at,
/// at the default qscale: just under the 1 % bound (measured: clips land
/// 0.01–0.02 below it, as the λ control follows the running error).
pub const LIVE_TARGET_ERROR: f64 = 0.98;

/// Who decides the levels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Planner {
    /// The file encoder: every level planned over the whole clip, λ searched
    /// for [`crate::lookahead::target_error`].
    File,
    /// Live, frame by frame, no look-ahead: [`Encoder::push`]'s hold band.
    Hold,
    /// Live with this many frames of look-ahead ([`FixedLag`]).
    Lag(usize),
}

impl Planner {
    /// What `salam send` runs by default at `fps`.
    pub fn live(fps: f64) -> Planner {
        Planner::Lag(default_latency_frames(fps))
    }
}

/// A live encoder: frames in, packets out, with the planner's look-ahead
/// in between (what `salam send` and `salam encode --live` run).
pub struct Live {
    enc: Encoder,
    lag: Option<FixedLag>,
    /// Confidence and capture time of the frames the planner still holds.
    waiting: VecDeque<(Option<[f32; NUM_FCP]>, u64)>,
}

impl Live {
    /// Wraps `enc`; `latency_frames` None is the hold band, Some(N) the
    /// fixed-lag planner with N frames of look-ahead.
    pub fn new(enc: Encoder, latency_frames: Option<usize>) -> Self {
        let lag = latency_frames.map(|n| {
            let keyint = enc.params().keyint;
            FixedLag::new(
                enc.codec_header(),
                keyint,
                n,
                LIVE_TARGET_ERROR * f64::from(enc.params().qscale) / 32.0,
            )
        });
        Live { enc, lag, waiting: VecDeque::new() }
    }

    /// The encoder inside (header, stats, intra requests).
    pub fn encoder(&mut self) -> &mut Encoder {
        &mut self.enc
    }

    /// Codes one frame captured at `timestamp_us`; returns what is ready.
    pub fn push(
        &mut self,
        fcps: &FcpSet,
        confidence: Option<&[f32; NUM_FCP]>,
        timestamp_us: u64,
    ) -> Vec<Packet> {
        let Some(lag) = self.lag.as_mut() else {
            return self.enc.push(fcps, confidence, timestamp_us).into_iter().collect();
        };
        self.waiting.push_back((confidence.copied(), timestamp_us));
        match lag.push(fcps) {
            Some(levels) => self.emit(&levels),
            None => Vec::new(),
        }
    }

    fn emit(&mut self, levels: &[i32]) -> Vec<Packet> {
        let Some((c, ts)) = self.waiting.pop_front() else { return Vec::new() };
        self.enc.push_planned(levels, c.as_ref(), ts).into_iter().collect()
    }

    /// Ends the stream: the frames still in the look-ahead, then `End`.
    pub fn finish(&mut self) -> Vec<Packet> {
        let rest = self.lag.as_mut().map(FixedLag::flush).unwrap_or_default();
        let mut out: Vec<Packet> = rest.iter().flat_map(|l| self.emit(l)).collect();
        out.extend(self.enc.finish());
        out
    }
}

/// Codes a whole clip (header, keyframe pieces, frame packets, `End`) with
/// timestamps at `fps`, levels decided by `planner`.
pub fn encode_clip(
    params: &Params,
    frames: &[FcpSet],
    confidence: Option<&[[f32; NUM_FCP]]>,
    fps: f64,
    size: (u16, u16),
    keyframe: Option<Vec<u8>>,
    planner: Planner,
) -> (Vec<Packet>, EncoderStats) {
    let Some(first) = frames.first() else {
        return (vec![Packet::End { seq: 0, frames: 0 }], EncoderStats::default());
    };
    let enc = Encoder::new(params.clone(), first, fps as f32, size.0, size.1);
    let header = enc.header();
    let (packets, stats) = encode_frames(enc, frames, confidence, fps, planner);
    (interleave_keyframe(header, packets, keyframe), stats)
}

/// The stream in sending order: the header, then the frame packets with one
/// keyframe piece after each (from the first I packet on), so the cartoon
/// starts at once and a slow link never carries the whole image in one go.
fn interleave_keyframe(header: Packet, packets: Vec<Packet>, keyframe: Option<Vec<u8>>) -> Vec<Packet> {
    let mut pieces: VecDeque<Packet> =
        keyframe.map(|k| keyframe_packets(&k, KEYFRAME_PIECE)).unwrap_or_default().into();
    let mut out = Vec::with_capacity(packets.len() + pieces.len() + 1);
    out.push(header);
    for p in packets {
        if matches!(p, Packet::End { .. }) {
            out.extend(pieces.drain(..));
        }
        let frame = matches!(p, Packet::Frame(_));
        out.push(p);
        if frame {
            out.extend(pieces.pop_front());
        }
    }
    out.extend(pieces);
    out
}

/// The frame, keep-alive and end packets of a clip.
fn encode_frames(
    enc: Encoder,
    frames: &[FcpSet],
    confidence: Option<&[[f32; NUM_FCP]]>,
    fps: f64,
    planner: Planner,
) -> (Vec<Packet>, EncoderStats) {
    let mut packets = vec![];
    let ts = |i: usize| (i as f64 * 1e6 / fps.max(1e-3)).round() as u64;
    let conf = |i: usize| confidence.and_then(|c| c.get(i));
    let mut live = match planner {
        Planner::File => {
            let mut enc = enc;
            let target = crate::lookahead::target_error(enc.params().qscale);
            let lp = crate::lookahead::LookaheadParams::default();
            let (planned, _) = crate::lookahead::plan_for_error(
                enc.codec_header(),
                frames,
                enc.params().keyint,
                target,
                &lp,
            );
            for (i, levels) in planned.iter().enumerate() {
                packets.extend(enc.push_planned(levels, conf(i), ts(i)));
            }
            packets.extend(enc.finish());
            return (packets, enc.stats().clone());
        }
        Planner::Hold => Live::new(enc, None),
        Planner::Lag(n) => Live::new(enc, Some(n)),
    };
    for (i, f) in frames.iter().enumerate() {
        packets.extend(live.push(f, conf(i), ts(i)));
    }
    packets.extend(live.finish());
    (packets, live.encoder().stats().clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_keyframe_follows_the_first_i_packet_one_piece_per_frame_packet() {
        let frames = crate::sample();
        let image: Vec<u8> = (0..3000u32).map(|i| i as u8).collect();
        let (pk, _) = encode_clip(
            &Params::default(),
            &frames,
            None,
            25.0,
            (640, 490),
            Some(image.clone()),
            Planner::Hold,
        );
        let kinds: Vec<char> = pk
            .iter()
            .take(6)
            .map(|p| match p {
                Packet::Header(_) => 'H',
                Packet::Frame(_) => 'F',
                Packet::Keyframe(_) => 'K',
                _ => '?',
            })
            .collect();
        assert_eq!(kinds, ['H', 'F', 'K', 'F', 'K', 'F']);
        assert_eq!(crate::packet::keyframe(&pk), Some(image));
        assert_eq!(crate::codec::decode_packets(&pk).unwrap().1.len(), frames.len());
    }
}
