//! One encoder run over a clip: the stream, its decode, and what it costs
//! — payload, envelope, whole-file and wire rates and the coding error.
//! `salam eval` and `salam bench wire` measure through this one function,
//! so their figures agree by construction.

use super::report::Rates;
use anyhow::{Context, Result, bail};
use fap::clip::{Planner, encode_clip};
use fap::codec::{EncoderStats, Params, coding_error, decode_packets};
use fap::packet::{Packet, Start, StreamHeader};
use fap::schema::{FcpSet, NUM_FCP};

/// Bytes each websocket message costs on the link beyond the packet.
pub use crate::cmd::encode::WIRE_OVERHEAD_BYTES;

/// The frames one run codes.
pub struct Clip<'a> {
    /// Input FCPs, entry k = frame k+1.
    pub frames: &'a [FcpSet],
    /// Per-point confidence (face-lost detection), when tracked.
    pub confidence: Option<&'a [[f32; NUM_FCP]]>,
    /// Frame rate.
    pub fps: f64,
    /// Frame size.
    pub size: (u16, u16),
}

/// A coded and decoded stream.
pub struct Coded {
    /// Every packet in sending order.
    pub packets: Vec<Packet>,
    /// The encoder's counters.
    pub stats: EncoderStats,
    /// The stream header (the receiver's model comes from it).
    pub header: StreamHeader,
    /// The decoded FCPs, one per input frame.
    pub decoded: Vec<FcpSet>,
    /// Rates and error.
    pub rates: Rates,
}

/// The file encoder's settings: not latency-bound, so as many frames per
/// packet as the envelope allows (what `salam encode` writes).
pub fn file_params(p: &Params) -> Params {
    Params { frames_per_packet: fap::packet::MAX_FRAMES, ..p.clone() }
}

/// Codes `clip` with `params` and `planner` (with `keyframe` interleaved
/// when given), decodes it and measures it.
pub fn code(clip: &Clip, params: &Params, planner: Planner, keyframe: Option<Vec<u8>>) -> Result<Coded> {
    let (packets, stats) =
        encode_clip(params, clip.frames, clip.confidence, clip.fps, clip.size, keyframe, planner);
    let (header, dec) = decode_packets(&packets).context("decoding our own stream")?;
    let decoded: Vec<FcpSet> = dec.iter().map(|d| d.fcps).collect();
    if decoded.len() != clip.frames.len() {
        bail!("decoded {} frames of {}", decoded.len(), clip.frames.len());
    }
    let [mean, max, _, _] = coding_error(clip.frames, &decoded);
    let secs = clip.frames.len() as f64 / clip.fps.max(1e-9);
    let kbps = |b: f64| b * 8.0 / secs / 1000.0;
    let messages = stats.packets + stats.keepalives;
    let rates = Rates {
        payload_kbps: kbps(stats.payload_bytes as f64),
        envelope_kbps: kbps((stats.packet_bytes - stats.payload_bytes) as f64),
        file_kbps: kbps(fap::container::write(&packets).len() as f64),
        wire_kbps: kbps((stats.packet_bytes + WIRE_OVERHEAD_BYTES * messages) as f64),
        error_mean_pct_iod: mean,
        error_max_pct_iod: max,
        messages,
        bits_per_frame: bits_per_frame(&packets, clip.frames.len()),
    };
    Ok(Coded { packets, stats, header, decoded, rates })
}

/// Payload bits of each frame: a packet's bits are shared out evenly over
/// the frames it codes; frames no packet codes (unchanged) get 0.
pub fn bits_per_frame(packets: &[Packet], frames: usize) -> Vec<u32> {
    let mut out = vec![0u32; frames];
    // The frame after the last one covered (a keep-alive also moves it).
    let mut next = 0usize;
    for p in packets {
        match p {
            Packet::Frame(f) => {
                let first = match f.start {
                    Start::Intra(n) => n as usize,
                    Start::After(skip) => next + skip as usize,
                };
                let count = usize::from(f.count.max(1));
                let each = (f.payload.len() * 8 / count) as u32;
                for slot in out.iter_mut().skip(first).take(count) {
                    *slot = each;
                }
                next = first + count;
            }
            Packet::KeepAlive { next: n, .. } => next = *n as usize,
            _ => {}
        }
    }
    out
}

/// Bytes of every packet as sent (header, keyframe, frames, keep-alives, end).
pub fn stream_bytes(packets: &[Packet]) -> u64 {
    packets.iter().map(|p| p.encode().len() as u64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use fap::packet::FramePacket;

    fn frame(start: Start, count: u8, bytes: usize) -> Packet {
        Packet::Frame(FramePacket { seq: 0, start, face_lost: false, count, payload: vec![0; bytes] })
    }

    #[test]
    fn bits_per_frame_follows_skips_and_keepalives() {
        let packets = [
            frame(Start::Intra(0), 1, 3),
            // Frames 1 and 2 unchanged; 3 and 4 share 4 bytes.
            frame(Start::After(2), 2, 4),
            // Nothing until frame 10.
            Packet::KeepAlive { seq: 2, next: 10 },
            frame(Start::After(1), 1, 1),
        ];
        assert_eq!(bits_per_frame(&packets, 12), vec![24, 0, 0, 16, 16, 0, 0, 0, 0, 0, 0, 8]);
    }

    #[test]
    fn measures_the_sample_and_decodes_every_frame() {
        let t = fap::Tracks::from_json(
            &std::fs::read_to_string(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/../../data/sample/speech_salam/fcp_gt.json"
            ))
            .unwrap(),
        )
        .unwrap();
        let clip = Clip { frames: &t.frames, confidence: None, fps: t.fps, size: (640, 490) };
        let c = code(&clip, &file_params(&Params::default()), Planner::File, None).unwrap();
        assert_eq!(c.decoded.len(), t.frames.len());
        let bits: u64 = c.rates.bits_per_frame.iter().map(|&b| u64::from(b)).sum();
        // Every payload bit lands on a frame, up to the even split's rounding.
        let payload = c.stats.payload_bytes * 8;
        assert!(bits <= payload && bits + 16 * c.stats.packets >= payload, "{bits} vs {payload}");
        assert!(c.rates.file_kbps > c.rates.payload_kbps && c.rates.wire_kbps > c.rates.payload_kbps);
    }
}
