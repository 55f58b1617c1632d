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

pub mod packet;
pub mod schema;
pub mod tracks;

pub use schema::{FcpSet, NUM_FCP, Point, Region};
pub use tracks::{Tracks, TracksError};
