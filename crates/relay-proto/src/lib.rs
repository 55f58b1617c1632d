//! What goes over a relay websocket, in one small crate so clients can speak
//! it without linking the relay (axum, NATS, rustls server side).
//!
//! * [`control`] — the JSON control vocabulary, binary framing and close codes (`proto/CONTROL.md`).
//! * [`role`] — what a connection may do in its room.

pub mod control;
pub mod role;

pub use role::{Role, UnknownRole};
