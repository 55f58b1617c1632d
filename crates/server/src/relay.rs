//! The relay's shared state: the room registry, the limits, the metrics and the
//! shutdown signal every connection watches.

use crate::config::Config;
use crate::control::{ConnId, ParticipantInfo};
use crate::metrics::Metrics;
use crate::room::{MemberHandle, Room, RoomStats};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU32, Ordering::Relaxed};
use std::sync::{Arc, Mutex};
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
    rooms: Mutex<HashMap<String, Arc<Room>>>,
    next_id: AtomicU32,
    shutdown: watch::Sender<bool>,
}

impl Relay {
    /// A relay with no rooms.
    pub fn new(config: Config) -> Self {
        Self {
            config,
            metrics: Metrics::default(),
            rooms: Mutex::new(HashMap::new()),
            next_id: AtomicU32::new(1),
            shutdown: watch::Sender::new(false),
        }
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
            None => rooms.entry(room.to_string()).or_insert_with(|| Arc::new(Room::new(room))).clone(),
        };
        if r.len() >= limits.max_participants_per_room {
            return Err(JoinError::RoomFull(limits.max_participants_per_room));
        }
        r.join(info, handle, Instant::now(), &self.metrics);
        Ok(r)
    }

    /// Leaves `room`, removing it when empty.
    pub fn leave(&self, room: &Arc<Room>, id: ConnId) {
        let mut rooms = self.rooms();
        if room.leave(id, &self.metrics) == 0 {
            rooms.remove(room.name());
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
        self.metrics.render(rooms, streams)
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
