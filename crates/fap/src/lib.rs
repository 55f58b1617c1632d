//! Salam's shared core: everything both ends of a call must agree on.
//!
//! Pure code only — no I/O, no async — so the sender, the receiver, the relay
//! and the browser decoder (which mirrors parts of this crate in JS) can all
//! rely on the same definitions.
//!
//! * [`schema`] — the 29 facial characteristic points (FCPs) and how they map
//!   onto iBUG-68 landmarks.
//! * [`tracks`] — the per-frame FCP positions file (`tracks.json`,
//!   `decoded.json`, `fcp_gt.json` all share it).
//! * [`fapu`], [`mapping`] — neutral model, FAP units, FCP ↔ FAP.
//! * [`faps`] — the FAP channel table and the decoded [`faps::FapFrame`].
//! * [`quant`], [`predict`], [`entropy`], [`bitstream`], [`codec`] — the codec stages.
//! * [`lookahead`] — the file encoder's whole-clip level choice (same bitstream).
//! * [`clip`] — a whole clip through either encoder (above both).
//! * [`packet`], [`container`] — the envelope (format 2) and the `.salam` file.
//! * [`patch`] — appearance patches of the mouth and eyes for the receiver's bank.
//! * [`fapfile`] — the MPEG-4 ASCII `.fap` format.
//!
//! Coding a call, end to end (the format is in `proto/SPEC.md`):
//!
//! ```
//! use fap::codec::{Decoder, Encoder, Params};
//! use fap::packet::Packet;
//! // Any 29 points will do for the example; normally frame 1 of the tracks.
//! let neutral: fap::FcpSet = std::array::from_fn(|i| [100.0 + 7.0 * i as f32, 80.0 + 3.0 * (i % 7) as f32]);
//! let mut enc = Encoder::new(Params::default(), &neutral, 25.0, 640, 480);
//! let Packet::Header(h) = enc.header() else { unreachable!() };
//! let mut dec = Decoder::new(&h).unwrap();
//! let mut shown = 0;
//! for t in 0..10u64 {
//!     // A still face: only frame 0 (an I-frame) is coded; the rest cost nothing.
//!     if let Some(Packet::Frame(p)) = enc.push(&neutral, None, t * 40_000) {
//!         shown += dec.decode(&p).unwrap().len();
//!     }
//! }
//! assert_eq!(shown, 1);
//! let Packet::End { seq, frames } = enc.finish()[0] else { unreachable!() };
//! assert_eq!(dec.hold_until(seq, frames).unwrap().len(), 9); // held frames
//! let file = fap::container::write(&[enc.header()]); // a `.salam` file
//! assert_eq!(&file[..5], b"SALAM");
//! ```

pub mod bitstream;
pub mod clip;
pub mod codec;
pub mod container;
pub mod entropy;
pub mod fapfile;
pub mod faps;
pub mod fapu;
pub mod lookahead;
pub mod mapping;
pub mod packet;
pub mod patch;
pub mod predict;
pub mod quant;
pub mod schema;
pub mod similarity;
pub mod tracks;

pub use schema::{FcpSet, NUM_FCP, Point, Region};
pub use tracks::{Tracks, TracksError};

/// The bundled sample's ground truth (`data/sample/speech_salam`), for the
/// crate's unit tests.
#[cfg(test)]
pub(crate) fn sample() -> Vec<FcpSet> {
    Tracks::from_json(include_str!("../../../data/sample/speech_salam/fcp_gt.json"))
        .expect("bundled sample parses")
        .frames
}
