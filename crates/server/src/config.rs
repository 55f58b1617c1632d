//! What the relay allows: limits and the token secret.

use std::sync::Arc;
use std::time::Duration;

/// Limits that protect the relay and its users from one misbehaving client.
#[derive(Debug, Clone)]
pub struct Limits {
    /// Largest websocket message accepted (bytes); larger closes with 1009.
    pub max_message_bytes: usize,
    /// Packets per second one publisher may send (with one second of burst); more closes with 1008.
    pub max_packets_per_sec: u32,
    /// Participants (publishers and viewers) per room; the next one is closed with 1013.
    pub max_participants_per_room: usize,
    /// Rooms per relay; a connection that would open one more is closed with 1013.
    pub max_rooms: usize,
    /// A connection that sends nothing (not even a pong) this long is closed with 1001.
    pub idle_timeout: Duration,
    /// Packets a viewer's queue holds before it starts losing P-frames.
    pub viewer_queue: usize,
    /// Packets kept per stream since its last I-frame for late joiners.
    pub resync_packets: usize,
    /// Bytes kept per stream since its last I-frame for late joiners.
    pub resync_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_message_bytes: 64 * 1024,
            max_packets_per_sec: 200,
            max_participants_per_room: 4096,
            max_rooms: 4096,
            idle_timeout: Duration::from_secs(30),
            viewer_queue: 256,
            resync_packets: 240,
            resync_bytes: 256 * 1024,
        }
    }
}

/// Everything `serve` needs besides the listener.
#[derive(Debug, Clone, Default)]
pub struct Config {
    /// The limits in force.
    pub limits: Limits,
    /// HMAC key for room tokens; `None` runs open (loopback only).
    pub secret: Option<Vec<u8>>,
    /// Web origins besides the relay's own whose pages may open websockets
    /// (`--allow-origin`); requests without `Origin` (native clients) always may.
    pub allowed_origins: Vec<String>,
    /// Bearer token for `/rooms` and `/metrics` (`SALAM_ADMIN_TOKEN`). They name
    /// participants and rooms, so with a room secret set they answer on the public
    /// listener only to this token; the admin listener (`--admin-addr`) wants it too
    /// when it is set.
    pub admin_token: Option<String>,
    /// Called with every text message a connection receives, before the relay
    /// handles it. Tests use it to inject a fault (a panic) into a connection
    /// task and check that the relay cleans up; `None` in `salam serve`.
    pub fault_hook: Option<FaultHook>,
}

/// A hook a test installs to inject faults ([`Config::fault_hook`]).
#[derive(Clone)]
pub struct FaultHook(pub Arc<dyn Fn(&str) + Send + Sync>);

impl std::fmt::Debug for FaultHook {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("FaultHook")
    }
}
