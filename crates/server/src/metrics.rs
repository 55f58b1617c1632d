//! Relay counters and the relay-latency histogram, rendered as Prometheus text.
//!
//! Plain atomics: the hot path (one fan-out per packet to thousands of viewers)
//! must not take a lock to count.

use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::Duration;

/// Upper bounds (seconds) of the latency histogram buckets.
pub const LATENCY_BUCKETS: [f64; 12] =
    [0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.02, 0.05, 0.1, 0.25, 1.0];

/// A limit that can close or refuse a connection, as labelled in
/// `salam_limit_hits_total{limit="…"}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Limit {
    /// Control messages per second.
    TextRate,
    /// Binary messages (packets) per second.
    PacketRate,
    /// Publisher bytes per second beyond the burst.
    ByteRate,
    /// Message size.
    MessageSize,
    /// Connections in total.
    Connections,
    /// Connections per client address.
    ConnectionsPerAddr,
    /// Connections per token.
    ConnectionsPerToken,
    /// Token lifetime.
    TokenLifetime,
}

impl Limit {
    /// Every limit, in the order of [`Metrics::limit_hits`].
    pub const ALL: [Limit; 8] = [
        Limit::TextRate,
        Limit::PacketRate,
        Limit::ByteRate,
        Limit::MessageSize,
        Limit::Connections,
        Limit::ConnectionsPerAddr,
        Limit::ConnectionsPerToken,
        Limit::TokenLifetime,
    ];

    /// The label value.
    pub fn label(self) -> &'static str {
        match self {
            Limit::TextRate => "text_rate",
            Limit::PacketRate => "packet_rate",
            Limit::ByteRate => "byte_rate",
            Limit::MessageSize => "message_size",
            Limit::Connections => "connections",
            Limit::ConnectionsPerAddr => "connections_per_addr",
            Limit::ConnectionsPerToken => "connections_per_token",
            Limit::TokenLifetime => "token_lifetime",
        }
    }
}

/// All counters of one relay.
#[derive(Default)]
pub struct Metrics {
    /// Open websocket connections.
    pub connections: AtomicU64,
    /// Connections accepted since start.
    pub connections_total: AtomicU64,
    /// Packets received from publishers.
    pub packets_in: AtomicU64,
    /// Bytes received from publishers.
    pub bytes_in: AtomicU64,
    /// Packets written to viewers.
    pub packets_out: AtomicU64,
    /// Bytes written to viewers.
    pub bytes_out: AtomicU64,
    /// Packets not delivered to a lagging viewer.
    pub drops: AtomicU64,
    /// Lagging viewers brought back at an I-frame.
    pub resyncs: AtomicU64,
    /// Keyframe requests sent to publishers.
    pub keyframe_requests: AtomicU64,
    /// Control messages not delivered because a control queue was full.
    pub control_drops: AtomicU64,
    /// Connections closed by the relay for a rule (limits, malformed input, idle).
    pub closes_policy: AtomicU64,
    /// Each limit's hits (a close or a refused upgrade), by limit.
    pub limit_hits: [AtomicU64; Limit::ALL.len()],
    latency: [AtomicU64; LATENCY_BUCKETS.len() + 1],
    latency_sum_ns: AtomicU64,
    latency_count: AtomicU64,
}

impl Metrics {
    /// Counts one hit of `limit`.
    pub fn hit(&self, limit: Limit) {
        self.limit_hits[limit as usize].fetch_add(1, Relaxed);
    }

    /// Records one packet's time from arrival at the relay to being handed to a viewer's socket.
    pub fn observe_latency(&self, d: Duration) {
        let s = d.as_secs_f64();
        let i = LATENCY_BUCKETS.iter().position(|&b| s <= b).unwrap_or(LATENCY_BUCKETS.len());
        self.latency[i].fetch_add(1, Relaxed);
        self.latency_sum_ns.fetch_add(d.as_nanos().min(u64::MAX as u128) as u64, Relaxed);
        self.latency_count.fetch_add(1, Relaxed);
    }

    /// Prometheus text exposition; `rooms` and `streams` are gauges the caller counts.
    pub fn render(&self, rooms: usize, streams: usize) -> String {
        let mut s = String::new();
        let mut one = |name: &str, kind: &str, help: &str, v: u64| {
            let _ = writeln!(s, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {v}");
        };
        one("salam_connections", "gauge", "Open websocket connections.", self.connections.load(Relaxed));
        one(
            "salam_connections_total",
            "counter",
            "Connections accepted.",
            self.connections_total.load(Relaxed),
        );
        one("salam_rooms", "gauge", "Rooms with at least one participant.", rooms as u64);
        one("salam_streams", "gauge", "Live published streams.", streams as u64);
        one("salam_packets_in_total", "counter", "Packets from publishers.", self.packets_in.load(Relaxed));
        one("salam_bytes_in_total", "counter", "Bytes from publishers.", self.bytes_in.load(Relaxed));
        one("salam_packets_out_total", "counter", "Packets to viewers.", self.packets_out.load(Relaxed));
        one("salam_bytes_out_total", "counter", "Bytes to viewers.", self.bytes_out.load(Relaxed));
        one("salam_drops_total", "counter", "Packets dropped for lagging viewers.", self.drops.load(Relaxed));
        one(
            "salam_resyncs_total",
            "counter",
            "Lagging viewers resynced at an I-frame.",
            self.resyncs.load(Relaxed),
        );
        one(
            "salam_keyframe_requests_total",
            "counter",
            "Keyframe requests sent to publishers.",
            self.keyframe_requests.load(Relaxed),
        );
        one(
            "salam_control_drops_total",
            "counter",
            "Control messages dropped (full control queue).",
            self.control_drops.load(Relaxed),
        );
        one(
            "salam_policy_closes_total",
            "counter",
            "Connections closed for a limit or bad input.",
            self.closes_policy.load(Relaxed),
        );
        let name = "salam_limit_hits_total";
        let _ = writeln!(s, "# HELP {name} Connections closed or refused, by the limit they hit.");
        let _ = writeln!(s, "# TYPE {name} counter");
        for l in Limit::ALL {
            let _ = writeln!(
                s,
                "{name}{{limit=\"{}\"}} {}",
                l.label(),
                self.limit_hits[l as usize].load(Relaxed)
            );
        }
        let name = "salam_relay_latency_seconds";
        let _ = writeln!(s, "# HELP {name} Packet arrival at the relay to handoff to a viewer socket.");
        let _ = writeln!(s, "# TYPE {name} histogram");
        let mut cum = 0;
        for (i, b) in LATENCY_BUCKETS.iter().enumerate() {
            cum += self.latency[i].load(Relaxed);
            let _ = writeln!(s, "{name}_bucket{{le=\"{b}\"}} {cum}");
        }
        cum += self.latency[LATENCY_BUCKETS.len()].load(Relaxed);
        let _ = writeln!(s, "{name}_bucket{{le=\"+Inf\"}} {cum}");
        let _ = writeln!(s, "{name}_sum {}", self.latency_sum_ns.load(Relaxed) as f64 / 1e9);
        let _ = writeln!(s, "{name}_count {}", self.latency_count.load(Relaxed));
        s
    }
}

/// Reads one sample (`name value`) from Prometheus text; for clients and tests.
pub use relay_proto::prom::sample;

/// How often `limit` was hit, from Prometheus text; for clients and tests.
pub fn limit_hits(text: &str, limit: Limit) -> Option<f64> {
    sample(text, &format!("salam_limit_hits_total{{limit=\"{}\"}}", limit.label()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_is_cumulative() {
        let m = Metrics::default();
        m.observe_latency(Duration::from_micros(50));
        m.observe_latency(Duration::from_millis(3));
        m.observe_latency(Duration::from_secs(5));
        let t = m.render(1, 2);
        assert!(t.contains("salam_relay_latency_seconds_bucket{le=\"0.0001\"} 1"), "{t}");
        assert!(t.contains("salam_relay_latency_seconds_bucket{le=\"0.005\"} 2"), "{t}");
        assert!(t.contains("salam_relay_latency_seconds_bucket{le=\"+Inf\"} 3"), "{t}");
        assert_eq!(sample(&t, "salam_rooms"), Some(1.0));
        assert_eq!(sample(&t, "salam_streams"), Some(2.0));
        assert_eq!(sample(&t, "salam_relay_latency_seconds_count"), Some(3.0));
        m.hit(Limit::ByteRate);
        let t = m.render(0, 0);
        assert_eq!(limit_hits(&t, Limit::ByteRate), Some(1.0));
        assert_eq!(limit_hits(&t, Limit::TextRate), Some(0.0));
    }
}
