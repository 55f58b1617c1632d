//! Appearance patches for a live stream (`salam send`, `salam call`): the
//! same chooser as `salam encode --patches` ([`crate::patches::Chooser`],
//! the same budget), fed as the stream goes. The encoder's look-ahead emits a
//! frame some frames after the camera took it, so the camera's luma waits
//! here under the frame number the encoder gives it until the packet holding
//! that frame comes out; the patches for it go just before that packet, so a
//! receiver has them from that frame on, as in a coded file.

use crate::patches::{Chooser, Params, PatchError, Stats};
use fap::packet::{Packet, StreamHeader};
use fap::patch::Patch;
use std::collections::BTreeMap;

/// Camera frames kept while their packet is not out yet: far more than any
/// look-ahead, so that a stalled encoder cannot make memory grow.
const MAX_WAITING: usize = 256;

/// The render-and-compare loop of one live stream.
pub struct LiveChooser {
    chooser: Chooser,
    decoder: fap::codec::Decoder,
    camera: BTreeMap<u32, Vec<f32>>,
    next: u32,
    epoch_us: u64,
    fps: f64,
}

impl LiveChooser {
    /// A chooser for the stream `header` starts with, whose receivers get the
    /// keyframe `blob`.
    pub fn new(header: &StreamHeader, blob: &[u8], params: Params) -> Result<LiveChooser, PatchError> {
        let fps = if header.fps.is_finite() && header.fps > 0.0 { f64::from(header.fps) } else { 25.0 };
        Ok(LiveChooser {
            chooser: Chooser::new(header, blob, params)?,
            decoder: fap::codec::Decoder::new(header)?,
            camera: BTreeMap::new(),
            next: 0,
            epoch_us: header.epoch_us,
            fps,
        })
    }

    /// The camera's luma (row by row) of the frame pushed to the encoder with
    /// capture time `captured_us`: numbered as the encoder numbers it (by
    /// time, never below the next number).
    pub fn camera(&mut self, captured_us: u64, luma: Vec<f32>) {
        let by_time = (captured_us.saturating_sub(self.epoch_us) as f64 * self.fps / 1e6).round();
        let index = if by_time < f64::from(u32::MAX) { (by_time as u32).max(self.next) } else { u32::MAX };
        self.next = index.saturating_add(1);
        self.camera.insert(index, luma);
        while self.camera.len() > MAX_WAITING {
            self.camera.pop_first();
        }
    }

    /// The patches to send just before `p` (an encoder packet about to go
    /// out): the chooser looks at every frame `p` decodes to whose camera
    /// frame it still has.
    pub fn before(&mut self, p: &Packet) -> Result<Vec<Patch>, PatchError> {
        let mut out = vec![];
        for d in self.decoder.feed(p)? {
            // Older frames will not come again (a skipped or held frame's luma).
            while self.camera.first_key_value().is_some_and(|(&k, _)| k < d.index) {
                self.camera.pop_first();
            }
            if let Some(luma) = self.camera.remove(&d.index) {
                out.extend(self.chooser.frame(&d, &luma)?);
            }
        }
        Ok(out)
    }

    /// What was sent and measured so far.
    pub fn stats(&self) -> &Stats {
        self.chooser.stats()
    }
}
