//! The relay's side of the cluster bridge: the hooks the room registry and the
//! connections call (all synchronous and non-blocking), the bus health, and its
//! counters for `/metrics`.
//!
//! A local call must never wait on NATS: everything bound for the bus goes
//! through a bounded queue with `try_send`, and is dropped (and counted) when
//! the queue is full, which is what a NATS outage looks like from here.

use super::wire::{self, NodeId};
use crate::control::ConnId;
use crate::room::{Room, Snapshot};
use bytes::Bytes;
use std::collections::HashMap;
use std::fmt::Write;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;
use tokio::sync::mpsc;

/// What the registry tells the bridge about rooms on this node.
#[derive(Debug)]
pub(crate) enum RoomEvent {
    /// First local participant: subscribe to the room's subject.
    Opened(String),
    /// Last local participant left: unsubscribe, drop the remote stand-ins.
    Closed(String),
}

/// One message waiting to be published.
pub(crate) struct Outgoing {
    pub subject: String,
    pub payload: Bytes,
    /// When it was queued: packets that waited out an outage are stale and are not sent.
    pub queued: Instant,
}

/// Bus counters, rendered after the relay's own.
#[derive(Default)]
pub struct BusMetrics {
    /// Times the NATS connection was lost.
    pub disconnects: AtomicU64,
    /// Messages handed to NATS.
    pub published: AtomicU64,
    /// Messages not published: queue full or too old after an outage.
    pub publish_drops: AtomicU64,
    /// Room messages received from other nodes.
    pub received: AtomicU64,
    /// Late-join state fetched from another node.
    pub syncs: AtomicU64,
    /// Late-join fetches that failed (owner silent or stream gone).
    pub sync_failures: AtomicU64,
    /// Remote streams ended because their node went silent.
    pub node_timeouts: AtomicU64,
    /// Bus messages that did not parse.
    pub malformed: AtomicU64,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The handle a [`crate::Relay`] holds once `--nats` is on.
pub struct Link {
    pub(crate) node: NodeId,
    pub(crate) client: async_nats::Client,
    rooms: mpsc::UnboundedSender<RoomEvent>,
    out: mpsc::Sender<Outgoing>,
    /// Per local publisher: the sequence number of its last packet on the bus.
    /// Publishing a packet and taking a snapshot both hold it, so a snapshot's
    /// sequence number is exactly that of its last packet.
    seqs: Mutex<HashMap<ConnId, Arc<Mutex<u64>>>>,
    /// Bus counters.
    pub metrics: Arc<BusMetrics>,
}

impl Link {
    pub(crate) fn new(
        node: NodeId,
        client: async_nats::Client,
        rooms: mpsc::UnboundedSender<RoomEvent>,
        out: mpsc::Sender<Outgoing>,
        metrics: Arc<BusMetrics>,
    ) -> Self {
        Self { node, client, rooms, out, seqs: Mutex::new(HashMap::new()), metrics }
    }

    /// Queues a message for the bus without waiting.
    pub(crate) fn send(&self, subject: String, payload: Bytes) {
        let item = Outgoing { subject, payload, queued: Instant::now() };
        if self.out.try_send(item).is_err() {
            self.metrics.publish_drops.fetch_add(1, Relaxed);
        }
    }

    fn seq_cell(&self, id: ConnId) -> Arc<Mutex<u64>> {
        lock(&self.seqs).entry(id).or_default().clone()
    }

    /// Runs `publish` (the local fan-out) and, if it accepted the packet, puts the
    /// packet on the room's subject with the publisher's next sequence number.
    pub fn publish<E>(
        &self,
        room: &str,
        from: ConnId,
        raw: &[u8],
        publish: impl FnOnce() -> Result<(), E>,
    ) -> Result<(), E> {
        let cell = self.seq_cell(from);
        let mut seq = lock(&cell);
        publish()?;
        *seq += 1;
        self.send(wire::room_subject(room), wire::encode_packet(self.node, from, *seq, raw));
        Ok(())
    }

    /// The late-join state of local stream `stream` and its sequence number.
    pub fn snapshot(&self, room: &Room, stream: ConnId) -> Option<(u64, Snapshot)> {
        let cell = lock(&self.seqs).get(&stream)?.clone();
        let seq = lock(&cell);
        room.snapshot(stream).map(|s| (*seq, s))
    }

    /// A local participant left `room`: if it ever published, the other nodes
    /// hear that it is gone.
    pub fn left(&self, room: &str, id: ConnId) {
        if lock(&self.seqs).remove(&id).is_some() {
            self.send(wire::room_subject(room), wire::encode_gone(self.node, id));
        }
    }

    /// The registry created `room` for a local participant.
    pub fn room_opened(&self, room: &str) {
        let _ = self.rooms.send(RoomEvent::Opened(room.to_string()));
    }

    /// The registry removed `room`: no local participant is left.
    pub fn room_closed(&self, room: &str) {
        let _ = self.rooms.send(RoomEvent::Closed(room.to_string()));
    }

    /// True while the NATS connection is up.
    pub fn connected(&self) -> bool {
        self.client.connection_state() == async_nats::connection::State::Connected
    }

    /// Prometheus text for the bus.
    pub fn render(&self) -> String {
        let m = &self.metrics;
        let mut s = String::new();
        let mut one = |name: &str, kind: &str, help: &str, v: u64| {
            let _ = writeln!(s, "# HELP {name} {help}\n# TYPE {name} {kind}\n{name} {v}");
        };
        one(
            "salam_nats_connected",
            "gauge",
            "1 while the NATS connection is up.",
            u64::from(self.connected()),
        );
        one(
            "salam_nats_disconnects_total",
            "counter",
            "NATS connection losses.",
            m.disconnects.load(Relaxed),
        );
        one(
            "salam_nats_published_total",
            "counter",
            "Messages published to NATS.",
            m.published.load(Relaxed),
        );
        one(
            "salam_nats_publish_drops_total",
            "counter",
            "Messages not published (queue full or stale after an outage).",
            m.publish_drops.load(Relaxed),
        );
        one(
            "salam_nats_received_total",
            "counter",
            "Room messages received from other nodes.",
            m.received.load(Relaxed),
        );
        one(
            "salam_nats_syncs_total",
            "counter",
            "Late-join states fetched from other nodes.",
            m.syncs.load(Relaxed),
        );
        one(
            "salam_nats_sync_failures_total",
            "counter",
            "Late-join fetches that failed.",
            m.sync_failures.load(Relaxed),
        );
        one(
            "salam_nats_node_timeouts_total",
            "counter",
            "Remote streams ended because their node went silent.",
            m.node_timeouts.load(Relaxed),
        );
        one(
            "salam_nats_malformed_total",
            "counter",
            "Bus messages that did not parse.",
            m.malformed.load(Relaxed),
        );
        s
    }
}
