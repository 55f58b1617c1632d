//! Coding a whole clip at once: the level above both encoders. The live
//! encoder ([`crate::codec::Encoder`]) decides frame by frame; the file
//! encoder plans every level over the clip first ([`crate::lookahead`]) and
//! feeds the plan through the same [`crate::codec::Encoder`], so the
//! bitstream is the same and neither module needs the other.

use crate::codec::{Encoder, EncoderStats, Params};
use crate::packet::{Packet, keyframe_packets};
use crate::schema::{FcpSet, NUM_FCP};

/// Keyframe images go into packets of at most this many bytes: small
/// enough that frame packets interleave with them on a slow link.
pub const KEYFRAME_PIECE: usize = 1024;

/// Codes a whole clip (header, keyframe pieces, frame packets, `End`) with timestamps at
/// `fps`. `lookahead` picks the file encoder ([`crate::lookahead`]: every
/// level chosen over the whole clip, mean error [`crate::lookahead::target_error`])
/// over the live, frame-by-frame one that `salam send` runs; the bitstream
/// is the same.
pub fn encode_clip(
    params: &Params,
    frames: &[FcpSet],
    confidence: Option<&[[f32; NUM_FCP]]>,
    fps: f64,
    size: (u16, u16),
    keyframe: Option<Vec<u8>>,
    lookahead: bool,
) -> (Vec<Packet>, EncoderStats) {
    let Some(first) = frames.first() else {
        return (vec![Packet::End { seq: 0, frames: 0 }], EncoderStats::default());
    };
    let mut enc = Encoder::new(params.clone(), first, fps as f32, size.0, size.1);
    let planned = lookahead.then(|| {
        let target = crate::lookahead::target_error(enc.params().qscale);
        let lp = crate::lookahead::LookaheadParams::default();
        crate::lookahead::plan_for_error(enc.codec_header(), frames, enc.params().keyint, target, &lp).0
    });
    let mut packets = vec![enc.header()];
    if let Some(k) = keyframe {
        packets.extend(keyframe_packets(&k, KEYFRAME_PIECE));
    }
    for (i, f) in frames.iter().enumerate() {
        let ts = (i as f64 * 1e6 / fps.max(1e-3)).round() as u64;
        let c = confidence.and_then(|c| c.get(i));
        packets.extend(match planned.as_ref().and_then(|p| p.get(i)) {
            Some(levels) => enc.push_planned(levels, c, ts),
            None => enc.push(f, c, ts),
        });
    }
    packets.extend(enc.finish());
    (packets, enc.stats().clone())
}
