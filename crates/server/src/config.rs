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
    /// Text (control) messages per second one connection may send (with one
    /// second of burst); more closes with 1008. Each `list` takes the room lock.
    pub max_text_per_sec: u32,
    /// Bytes per second one publisher may send, sustained; more closes with
    /// 1008. A call needs well under 1 kbit/s; the message-size and packet
    /// limits alone would allow 12.5 MiB/s.
    pub max_publish_bytes_per_sec: u32,
    /// Bytes a publisher may send above the sustained rate at once: room for a
    /// texture keyframe (the relay keeps up to 2 MiB of keyframe pieces).
    pub publish_burst_bytes: u32,
    /// Open connections in total; the next upgrade is refused with HTTP 503.
    pub max_connections: usize,
    /// Open connections per client IP address; the next is refused with HTTP 429.
    pub max_connections_per_addr: usize,
    /// Open connections per token; the next is refused with HTTP 429.
    pub max_connections_per_token: usize,
    /// Tokens whose expiry lies further ahead than this are refused (HTTP 401):
    /// a leaked token must not be good for ever. `salam token` mints no longer ones.
    pub max_token_lifetime: Duration,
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
            max_text_per_sec: 20,
            max_publish_bytes_per_sec: 64 * 1024,
            publish_burst_bytes: 2 * 1024 * 1024,
            max_connections: 16_384,
            max_connections_per_addr: 128,
            max_connections_per_token: 64,
            max_token_lifetime: Duration::from_secs(crate::token::DEFAULT_MAX_LIFETIME_S),
            max_participants_per_room: 4096,
            max_rooms: 4096,
            idle_timeout: Duration::from_secs(30),
            viewer_queue: 256,
            resync_packets: 240,
            resync_bytes: 256 * 1024,
        }
    }
}

impl Limits {
    /// The connection caps checked before an upgrade.
    pub fn caps(&self) -> crate::admission::Caps {
        crate::admission::Caps {
            total: self.max_connections,
            per_addr: self.max_connections_per_addr,
            per_token: self.max_connections_per_token,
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
