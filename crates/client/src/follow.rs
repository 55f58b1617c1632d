//! Following one relayed stream: its header makes the decoder, its packets
//! become FCP frames, and after a decode error (packets the relay dropped for
//! a lagging viewer) P packets are skipped until an I-frame, with one
//! keyframe request to the publisher.

use fap::codec::{DecodedFrame, Decoder};
use fap::packet::{AudioPacket, Packet, StreamHeader};

/// One stream's decoding and resync state.
#[derive(Default)]
pub struct Follower {
    header: Option<StreamHeader>,
    decoder: Option<Decoder>,
    waiting_intra: bool,
    ended: bool,
    resyncs: u64,
}

/// What one packet gave.
#[derive(Debug, Default)]
pub struct Step {
    /// Frames decoded from it, in order.
    pub frames: Vec<DecodedFrame>,
    /// Ask the publisher for an I-frame (a packet could not be decoded).
    pub ask_keyframe: bool,
    /// The voice it carried (the caller decodes it; it needs no face state).
    pub audio: Option<AudioPacket>,
}

impl Follower {
    /// Feeds one packet of the stream.
    pub fn packet(&mut self, p: Packet) -> Step {
        let r = match p {
            Packet::Header(h) => {
                self.decoder = match Decoder::new(&h) {
                    Ok(d) => Some(d),
                    Err(e) => {
                        tracing::warn!("unusable stream header: {e}");
                        None
                    }
                };
                self.header = Some(h);
                self.waiting_intra = false;
                self.ended = false;
                return Step::default();
            }
            Packet::Frame(f) => {
                if self.waiting_intra && !f.is_intra() {
                    // Already asked: P packets cannot decode until the I-frame.
                    return Step::default();
                }
                if f.is_intra() && self.waiting_intra {
                    self.resyncs += 1;
                }
                self.decoder.as_mut().map(|d| (f.seq, d.decode(&f)))
            }
            Packet::KeepAlive { seq, next } => self.decoder.as_mut().map(|d| (seq, d.hold_until(seq, next))),
            // Pictures for the renderer, not the FAP decoder: the caller keeps them.
            Packet::Keyframe(_) | Packet::Patch(_) => None,
            Packet::Audio(a) => return Step { audio: Some(a), ..Step::default() },
            Packet::End { seq, frames } => {
                // The frames since the last packet held still to the end.
                self.ended = true;
                self.decoder.as_mut().map(|d| (seq, d.hold_until(seq, frames)))
            }
        };
        match r {
            None => Step::default(),
            Some((_, Ok(frames))) => {
                self.waiting_intra = false;
                Step { frames, ..Step::default() }
            }
            Some((seq, Err(e))) => {
                tracing::warn!("packet #{seq}: {e}; asking for an I-frame");
                self.waiting_intra = true;
                Step { ask_keyframe: true, ..Step::default() }
            }
        }
    }

    /// The stream's current header, once one came.
    pub fn header(&self) -> Option<&StreamHeader> {
        self.header.as_ref()
    }

    /// The stream sent its End (a later header starts it again).
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// Marks the stream ended (the relay said `stream_ended`).
    pub fn end(&mut self) {
        self.ended = true;
    }

    /// Times the stream was picked up again at an I-frame after a loss.
    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fap::codec::{Encoder, Params};

    /// The bundled sample's first `frames` ground-truth frames, coded live
    /// with an I-frame every 10: header, frame packets, End.
    fn clip(frames: usize) -> Vec<Packet> {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam/fcp_gt.json");
        let t = fap::Tracks::from_json(&std::fs::read_to_string(path).unwrap()).unwrap();
        let params = Params { keyint: 10, frames_per_packet: 1, ..Params::default() };
        let enc = Encoder::new(params, &t.frames[0], 25.0, 640, 490);
        let mut live = fap::clip::Live::new(enc, Some(0));
        let mut out = vec![live.encoder().header()];
        for f in &t.frames[..frames] {
            out.extend(live.push(f, None, 0));
        }
        out.extend(live.finish());
        out
    }

    #[test]
    fn a_lost_packet_waits_for_the_next_i_frame_and_asks_once() {
        let packets = clip(40);
        let mut whole = Follower::default();
        let all: usize = packets.iter().cloned().map(|p| whole.packet(p).frames.len()).sum();
        assert!(all >= 40 && whole.ended() && whole.resyncs() == 0);

        // Drop a P packet that another P packet follows: that one fails, one
        // request goes out, the P packets after it are skipped, the next I packet resyncs.
        let is_p = |p: &Packet| matches!(p, Packet::Frame(f) if !f.is_intra());
        let drop = (1..packets.len() - 1).find(|&i| is_p(&packets[i]) && is_p(&packets[i + 1])).unwrap();
        let lossy: Vec<Packet> =
            packets.iter().enumerate().filter(|(i, _)| *i != drop).map(|(_, p)| p.clone()).collect();
        assert_eq!(lossy.len() + 1, packets.len(), "one P packet dropped");
        let mut f = Follower::default();
        let steps: Vec<Step> = lossy.into_iter().map(|p| f.packet(p)).collect();
        assert_eq!(steps.iter().filter(|s| s.ask_keyframe).count(), 1);
        assert_eq!(f.resyncs(), 1);
        let got: usize = steps.iter().map(|s| s.frames.len()).sum();
        assert!(got < all && got > all / 2, "{got} of {all} frames after the loss");
    }
}
