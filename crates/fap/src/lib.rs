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
//! * [`packet`], [`container`] — the postcard envelope and the `.salam` file.
//! * [`fapfile`] — the MPEG-4 ASCII `.fap` format.

pub mod bitstream;
pub mod codec;
pub mod container;
pub mod entropy;
pub mod fapfile;
pub mod faps;
pub mod fapu;
pub mod mapping;
pub mod packet;
pub mod predict;
pub mod quant;
pub mod schema;
pub mod tracks;

pub use schema::{FcpSet, NUM_FCP, Point, Region};
pub use tracks::{Tracks, TracksError};
