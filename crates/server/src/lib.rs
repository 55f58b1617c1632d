//! Salam relay server: websocket rooms that fan a publisher's packets out to
//! viewers, with late-join resync, backpressure, tokens and metrics.
//!
//! * [`app`] — routes and `serve` (graceful shutdown).
//! * [`relay`] — the room registry and shared state.
//! * [`cluster`] — rooms across relay nodes over NATS (`--nats`).
//! * [`room`] — fan-out, late-join replay and the lagging-viewer policy.
//! * [`admission`] — connection caps (total, per address, per token) before the upgrade.
//! * [`conn`] — one websocket: rules, limits, reader and writer tasks.
//! * [`control`] — re-export of `relay_proto::control`, the JSON control vocabulary and binary framing (`proto/CONTROL.md`).
//! * [`tls`] — rustls for `serve --tls-cert/--tls-key`.
//! * [`token`] — HMAC-SHA256 room tokens.
//! * [`metrics`] — Prometheus counters and the latency histogram.
//! * [`web`] — the embedded browser receiver (`/`, `/room/{room}`, `/web/…`) and the Origin rule.

pub mod admission;
pub mod app;
pub mod cluster;
pub mod config;
pub mod conn;
pub use relay_proto::control;
pub mod metrics;
pub mod relay;
pub mod room;
pub mod tls;
pub mod token;
pub mod web;

pub use app::{
    ServeError, admin_router, check_admin_bind, check_bind, router, serve, serve_admin, serve_tls,
};
pub use config::{Config, FaultHook, Limits};
pub use relay::Relay;
pub use token::{Claims, Role};
