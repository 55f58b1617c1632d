//! The relay's shared state: the room registry, the limits, the metrics and the
//! shutdown signal every connection watches.

use crate::admission::Admission;
use crate::cluster::Link;
use crate::config::Config;
use crate::control::{ConnId, ParticipantInfo};
use crate::metrics::Metrics;
use crate::room::{MemberHandle, PublishError, Room, RoomStats};
use fap::packet::Packet;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU32, Ordering::Relaxed};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;
use thiserror::Error;
use tokio::sync::watch;

/// Why a participant could not join.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum JoinError {
    /// The relay already holds its maximum number of rooms.
    #[error("server full: {0} rooms")]
    ServerFull(usize),
    /// The room already holds its maximum number of participants.
    #[error("room full: {0} participants")]
    RoomFull(usize),
}

/// State shared by every connection of one relay.
pub struct Relay {
    /// Limits and secret.
    pub config: Config,
    /// Counters for `/metrics`.
    pub metrics: Metrics,
    /// Open connections in total, per address and per token, for the caps.
    pub admission: Admission,
    rooms: Mutex<HashMap<String, Arc<Room>>>,
    next_id: AtomicU32,
    shutdown: watch::Sender<bool>,
    /// The NATS bridge, when this relay is one node of a cluster (`cluster::start`).
    link: OnceLock<Link>,
}

impl Relay {
    /// A relay with no rooms.
    pub fn new(config: Config) -> Self {
        Self {
            config,
            metrics: Metrics::default(),
            admission: Admission::default(),
            rooms: Mutex::new(HashMap::new()),
            next_id: AtomicU32::new(1),
            shutdown: watch::Sender::new(false),
            link: OnceLock::new(),
        }
    }

    /// Makes this relay a node of a cluster; false if it already is one.
    pub fn attach(&self, link: Link) -> bool {
        self.link.set(link).is_ok()
    }

    /// The cluster bridge's handle, if `--nats` is on.
    pub fn link(&self) -> Option<&Link> {
        self.link.get()
    }

    /// The room called `name`, if it has participants here.
    pub fn room(&self, name: &str) -> Option<Arc<Room>> {
        self.rooms().get(name).cloned()
    }

    fn rooms(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<Room>>> {
        self.rooms.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A fresh participant id.
    pub fn next_id(&self) -> ConnId {
        self.next_id.fetch_add(1, Relaxed)
    }

    /// Joins `room` (creating it within the room limit).
    pub fn join(
        &self,
        room: &str,
        info: ParticipantInfo,
        handle: MemberHandle,
    ) -> Result<Arc<Room>, JoinError> {
        let limits = &self.config.limits;
        // Holding the registry lock across the join keeps "last one out removes the room"
        // and "first one in creates it" from racing.
        let mut rooms = self.rooms();
        let r = match rooms.get(room) {
            Some(r) => r.clone(),
            None if rooms.len() >= limits.max_rooms => return Err(JoinError::ServerFull(limits.max_rooms)),
            None => {
                if let Some(l) = self.link() {
                    l.room_opened(room);
                }
                rooms.entry(room.to_string()).or_insert_with(|| Arc::new(Room::new(room))).clone()
            }
        };
        if r.len() >= limits.max_participants_per_room {
            return Err(JoinError::RoomFull(limits.max_participants_per_room));
        }
        r.join(info, handle, Instant::now(), &self.metrics);
        Ok(r)
    }

    /// Adds the stand-in of another node's publisher to `room`, if the room is
    /// still the one registered here; false if it closed or is full.
    pub fn join_remote(&self, room: &Arc<Room>, info: ParticipantInfo, handle: MemberHandle) -> bool {
        let rooms = self.rooms();
        let current = rooms.get(room.name()).is_some_and(|r| Arc::ptr_eq(r, room));
        if !current || room.len() >= self.config.limits.max_participants_per_room {
            return false;
        }
        room.join_remote(info, handle, Instant::now(), &self.metrics);
        true
    }

    /// Takes one packet of local publisher `from`: fans it out in `room` and, on a
    /// cluster node, puts it on the bus for the other nodes.
    pub fn publish(
        &self,
        room: &Room,
        from: ConnId,
        packet: &Packet,
        raw: &[u8],
        now: Instant,
    ) -> Result<(), PublishError> {
        let local = || room.publish(from, packet, raw, now, &self.config.limits, &self.metrics);
        match self.link() {
            None => local(),
            Some(l) => l.publish(room.name(), from, raw, local),
        }
    }

    /// Leaves `room`, removing it when no local participant is left (the
    /// stand-ins of remote publishers do not keep a room alive).
    pub fn leave(&self, room: &Arc<Room>, id: ConnId) {
        let mut rooms = self.rooms();
        room.leave(id, &self.metrics);
        if let Some(l) = self.link() {
            l.left(room.name(), id);
        }
        let current = rooms.get(room.name()).is_some_and(|r| Arc::ptr_eq(r, room));
        if current && room.local_len() == 0 {
            rooms.remove(room.name());
            if let Some(l) = self.link() {
                l.room_closed(room.name());
            }
        }
    }

    /// `/healthz`: this node serves (always, while it runs) and, on a cluster
    /// node, whether the bus is up. A NATS outage does not make the node
    /// unhealthy: it still carries every call whose participants are all here.
    pub fn health(&self) -> String {
        match self.link() {
            None => "ok\n".into(),
            Some(l) if l.connected() => "ok\nnats: connected\n".into(),
            Some(_) => "ok\nnats: disconnected (local calls only)\n".into(),
        }
    }

    /// Rooms and live streams, for the gauges.
    pub fn counts(&self) -> (usize, usize) {
        let rooms: Vec<Arc<Room>> = self.rooms().values().cloned().collect();
        (rooms.len(), rooms.iter().map(|r| r.stream_count()).sum())
    }

    /// Every room's figures, sorted by name.
    pub fn stats(&self) -> Vec<RoomStats> {
        let rooms: Vec<Arc<Room>> = self.rooms().values().cloned().collect();
        let mut out: Vec<RoomStats> = rooms.iter().map(|r| r.stats()).collect();
        out.sort_by(|a, b| a.name.cmp(&b.name));
        out
    }

    /// Prometheus text for `/metrics`.
    pub fn render_metrics(&self) -> String {
        let (rooms, streams) = self.counts();
        let mut text = self.metrics.render(rooms, streams);
        if let Some(l) = self.link() {
            text.push_str(&l.render());
        }
        text
    }

    /// Tells every connection to close (1001) and new ones to go away.
    pub fn begin_shutdown(&self) {
        self.shutdown.send_replace(true);
    }

    /// A receiver that changes to `true` at shutdown.
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown.subscribe()
    }
}
