//! What goes over a relay websocket, in one small crate so clients can speak
//! it without linking the relay (axum, NATS, rustls server side).
//!
//! * [`control`] — the JSON control vocabulary, binary framing and close codes (`proto/CONTROL.md`).
//! * [`role`] — what a connection may do in its room.
//! * [`prom`] — reading numbers back out of the relay's `/metrics` text.
//! * `tls` (feature `tls`) — the PEM and provider helpers of both `wss://` ends.

pub mod control;
pub mod prom;
pub mod role;
#[cfg(feature = "tls")]
pub mod tls;

pub use role::{Role, UnknownRole};
