//! Rooms that span relay nodes, over NATS (`salam serve --nats URL`).
//!
//! Each node publishes the packets of the streams it hosts on the room's
//! subject, and subscribes to the subjects of the rooms that have local
//! participants. A stream from another node enters the local room through a
//! stand-in publisher (`Room::join_remote`), so the local room applies its own
//! late-join replay, lagging-viewer policy and keyframe requests exactly as for
//! a local publisher; the stand-in's keyframe requests go back to the owning node.
//!
//! Late join across nodes is a request to the owning node: the first packet of
//! a stream this node has not seen (or one after a gap) triggers a `sync`
//! request, answered with the stream's header and packets since its last
//! I-frame; live packets that arrive meanwhile wait and are replayed after it.
//! Nodes send a heartbeat every second; a node silent for three seconds is
//! dead, and its streams end here. See `proto/CONTROL.md`, "Cluster bus".

mod link;
pub mod wire;

pub use link::{BusMetrics, Link};

use crate::control::{ConnId, ParticipantInfo, ServerMsg};
use crate::relay::Relay;
use crate::room::{Ctrl, MemberHandle, Room, Snapshot};
use crate::token::Role;
use bytes::Bytes;
use fap::packet::Packet;
use futures_util::StreamExt;
use link::{Outgoing, RoomEvent};
use std::collections::HashMap;
use std::hash::{BuildHasher, RandomState};
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use wire::{NodeId, RoomMsg};

/// How often a node says it is alive.
const HEARTBEAT: Duration = Duration::from_secs(1);
/// Silence after which a node counts as dead and its streams end elsewhere.
const NODE_TIMEOUT: Duration = Duration::from_secs(3);
/// How long a late-join request may take before it is given up (the next packet retries).
const SYNC_TIMEOUT: Duration = Duration::from_secs(2);
/// Packets older than this when NATS takes them again are not worth sending.
const MAX_AGE: Duration = Duration::from_secs(1);
/// Messages waiting for NATS; beyond that they are dropped and counted.
const OUT_QUEUE: usize = 8192;
/// Live packets held for one stream while its late-join state is on the way.
const PENDING_MAX: usize = 1024;
/// Control messages to the stand-ins (welcome, joins, keyframe requests) waiting to be read.
const PROXY_CTRL_QUEUE: usize = 8192;

/// Why the bridge could not start.
#[derive(Debug, Error)]
pub enum ClusterError {
    /// The URL does not parse or the client refused it.
    #[error("NATS {0}: {1}")]
    Connect(String, String),
    /// The relay already has a bridge.
    #[error("the relay is already attached to a cluster")]
    AlreadyAttached,
}

/// A stream of another node, as this node follows it.
struct Remote {
    /// The local room it feeds (compared by identity: a room closed and reopened is new).
    room: Arc<Room>,
    /// The stand-in publisher, once the first late-join state arrived.
    proxy: Option<ConnId>,
    /// Sequence number of the last packet fed to the room.
    last_seq: u64,
    /// While a late-join request is out: the live packets that arrived meanwhile.
    pending: Option<Vec<(u64, Bytes)>>,
}

/// Which remote stream: room, owning node, its id there.
type Key = (String, NodeId, ConnId);

#[derive(Default)]
struct Remotes {
    by_key: HashMap<Key, Remote>,
    by_proxy: HashMap<ConnId, Key>,
}

/// The running bridge: what its tasks share.
struct Bridge {
    relay: Arc<Relay>,
    client: async_nats::Client,
    node: NodeId,
    metrics: Arc<BusMetrics>,
    remotes: Mutex<Remotes>,
    /// When each other node was last heard from (heartbeat or any message).
    heard: Mutex<HashMap<NodeId, Instant>>,
    /// Stand-ins share one control queue; the bridge reads it for keyframe requests.
    proxy_ctrl: mpsc::Sender<Ctrl>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

fn random_node_id() -> NodeId {
    // std's RandomState is seeded from the OS: no extra dependency for 64 random bits.
    RandomState::new().hash_one((std::process::id(), Instant::now()))
}

/// Connects `relay` to the NATS server at `url` and starts the bridge tasks. It
/// returns at once: if NATS is not up yet the node serves local calls and joins
/// the cluster when NATS comes (reported in `/healthz` and `/metrics`).
pub async fn start(relay: Arc<Relay>, url: &str) -> Result<(), ClusterError> {
    let metrics = Arc::new(BusMetrics::default());
    let m = metrics.clone();
    let client = async_nats::ConnectOptions::new()
        .name("salam-relay")
        .no_echo()
        .retry_on_initial_connect()
        .max_reconnects(None)
        // Reconnect quickly: while NATS is away, rooms are cut in two.
        .reconnect_delay_callback(|attempts| Duration::from_millis((attempts as u64 * 100).min(1000)))
        .request_timeout(Some(SYNC_TIMEOUT))
        .event_callback(move |ev| {
            let m = m.clone();
            async move {
                match ev {
                    async_nats::Event::Disconnected => {
                        m.disconnects.fetch_add(1, Relaxed);
                        tracing::warn!("NATS disconnected: local calls only until it is back");
                    }
                    async_nats::Event::Connected => tracing::info!("NATS connected"),
                    other => tracing::debug!("NATS: {other}"),
                }
            }
        })
        .connect(url)
        .await
        .map_err(|e| ClusterError::Connect(url.to_string(), e.to_string()))?;
    let node = random_node_id();
    let (rooms_tx, rooms_rx) = mpsc::unbounded_channel();
    let (out_tx, out_rx) = mpsc::channel(OUT_QUEUE);
    let (ctrl_tx, ctrl_rx) = mpsc::channel(PROXY_CTRL_QUEUE);
    let link = Link::new(node, client.clone(), rooms_tx, out_tx, metrics.clone());
    if !relay.attach(link) {
        return Err(ClusterError::AlreadyAttached);
    }
    tracing::info!(node = format!("{node:016x}"), url, "joined the cluster bus");
    let bridge = Arc::new(Bridge {
        relay,
        client,
        node,
        metrics,
        remotes: Mutex::default(),
        heard: Mutex::default(),
        proxy_ctrl: ctrl_tx,
    });
    tokio::spawn(bridge.clone().publish_loop(out_rx));
    tokio::spawn(bridge.clone().room_loop(rooms_rx));
    tokio::spawn(bridge.clone().inbox_loop());
    tokio::spawn(bridge.clone().heartbeat_loop());
    tokio::spawn(bridge.proxy_ctrl_loop(ctrl_rx));
    Ok(())
}

impl Bridge {
    fn link(&self) -> Option<&Link> {
        self.relay.link()
    }

    fn send(&self, subject: String, payload: Bytes) {
        if let Some(l) = self.link() {
            l.send(subject, payload);
        }
    }

    /// The one task that talks to NATS for outgoing traffic, so a stalled
    /// connection stalls only this queue (which then drops), never a room.
    async fn publish_loop(self: Arc<Self>, mut rx: mpsc::Receiver<Outgoing>) {
        while let Some(o) = rx.recv().await {
            if o.queued.elapsed() > MAX_AGE {
                self.metrics.publish_drops.fetch_add(1, Relaxed);
                continue;
            }
            match self.client.publish(o.subject, o.payload).await {
                Ok(()) => self.metrics.published.fetch_add(1, Relaxed),
                Err(_) => self.metrics.publish_drops.fetch_add(1, Relaxed),
            };
        }
    }

    /// Subscribes to a room's subject while it has local participants.
    async fn room_loop(self: Arc<Self>, mut rx: mpsc::UnboundedReceiver<RoomEvent>) {
        let mut subs: HashMap<String, JoinHandle<()>> = HashMap::new();
        while let Some(ev) = rx.recv().await {
            match ev {
                RoomEvent::Opened(room) => {
                    let sub = match self.client.subscribe(wire::room_subject(&room)).await {
                        Ok(s) => s,
                        Err(e) => {
                            tracing::warn!(room, "NATS subscribe: {e}");
                            continue;
                        }
                    };
                    let me = self.clone();
                    let name = room.clone();
                    let task = tokio::spawn(async move {
                        let mut sub = sub;
                        while let Some(msg) = sub.next().await {
                            me.on_room_message(&name, &msg.payload);
                        }
                    });
                    if let Some(old) = subs.insert(room, task) {
                        old.abort();
                    }
                }
                RoomEvent::Closed(room) => {
                    // Dropping the subscriber (with its task) unsubscribes.
                    if let Some(t) = subs.remove(&room) {
                        t.abort();
                    }
                    let mut r = lock(&self.remotes);
                    let gone: Vec<Key> = r.by_key.keys().filter(|k| k.0 == room).cloned().collect();
                    for k in gone {
                        self.drop_remote(&mut r, &k);
                    }
                }
            }
        }
    }

    /// Forgets a remote stream; its stand-in leaves the room (viewers see the stream end).
    fn drop_remote(&self, r: &mut Remotes, key: &Key) {
        if let Some(rem) = r.by_key.remove(key)
            && let Some(p) = rem.proxy
        {
            r.by_proxy.remove(&p);
            self.relay.leave(&rem.room, p);
        }
    }

    fn on_room_message(self: &Arc<Self>, room_name: &str, payload: &Bytes) {
        let msg = match wire::decode_room(payload) {
            Ok(m) => m,
            Err(e) => {
                self.metrics.malformed.fetch_add(1, Relaxed);
                tracing::debug!(room = room_name, "bus: {e}");
                return;
            }
        };
        let (node, stream) = match &msg {
            RoomMsg::Packet { node, stream, .. } | RoomMsg::Gone { node, stream } => (*node, *stream),
        };
        if node == self.node {
            return;
        }
        self.metrics.received.fetch_add(1, Relaxed);
        lock(&self.heard).insert(node, Instant::now());
        let key: Key = (room_name.to_string(), node, stream);
        let mut r = lock(&self.remotes);
        let (seq, packet) = match msg {
            RoomMsg::Gone { .. } => return self.drop_remote(&mut r, &key),
            RoomMsg::Packet { seq, packet, .. } => (seq, packet),
        };
        let Some(room) = self.relay.room(room_name) else { return };
        if r.by_key.get(&key).is_some_and(|e| !Arc::ptr_eq(&e.room, &room)) {
            self.drop_remote(&mut r, &key);
        }
        let e = r.by_key.entry(key.clone()).or_insert_with(|| Remote {
            room,
            proxy: None,
            last_seq: 0,
            pending: None,
        });
        if let Some(p) = &mut e.pending {
            if p.len() < PENDING_MAX {
                p.push((seq, packet));
            }
            return;
        }
        if let Some(proxy) = e.proxy {
            if seq <= e.last_seq {
                return; // a duplicate, or a stale packet flushed after an outage
            }
            if seq == e.last_seq + 1 {
                e.last_seq = seq;
                self.feed(&e.room, proxy, &packet);
                return;
            }
            // Packets were lost on the bus: nobody here may get P-frames until
            // the stream is whole again, which the owner's late-join state makes it.
            e.room.await_keyframe(proxy);
        }
        e.pending = Some(vec![(seq, packet)]);
        tokio::spawn(self.clone().sync(key));
    }

    /// Hands one packet of a remote stream to the local room, as its stand-in.
    fn feed(&self, room: &Room, proxy: ConnId, raw: &Bytes) {
        let packet = match Packet::decode(raw) {
            Ok(p) => p,
            Err(e) => {
                self.metrics.malformed.fetch_add(1, Relaxed);
                tracing::debug!("bus packet: {e}");
                return;
            }
        };
        let r = &self.relay;
        if let Err(e) = room.publish(proxy, &packet, raw, Instant::now(), &r.config.limits, &r.metrics) {
            tracing::debug!(proxy, "remote stream: {e}");
        }
    }

    /// Fetches a remote stream's late-join state from its node, then replays it
    /// and the live packets that arrived meanwhile into the local room.
    async fn sync(self: Arc<Self>, key: Key) {
        let (room_name, node, stream) = (&key.0, key.1, key.2);
        let req =
            self.client.request(wire::node_subject(node, "sync"), wire::encode_target(stream, room_name));
        let snap = match tokio::time::timeout(SYNC_TIMEOUT, req).await {
            Ok(Ok(reply)) => wire::decode_snapshot(&reply.payload).ok().flatten(),
            _ => None,
        };
        let mut r = lock(&self.remotes);
        let Some(snap) = snap else {
            self.metrics.sync_failures.fetch_add(1, Relaxed);
            // Stream gone or owner silent: forget it; its next packet (if any) tries again.
            return self.drop_remote(&mut r, &key);
        };
        self.metrics.syncs.fetch_add(1, Relaxed);
        let Some(e) = r.by_key.get_mut(&key) else { return };
        let (seq, snap): (u64, Snapshot) = snap;
        let proxy = match e.proxy {
            Some(p) => p,
            None => {
                let id = self.relay.next_id();
                let info = ParticipantInfo { id, name: snap.name.clone(), role: Role::Publish };
                let (media, _) = mpsc::channel(1);
                let handle = MemberHandle { media, ctrl: self.proxy_ctrl.clone() };
                if !self.relay.join_remote(&e.room, info, handle) {
                    // The room closed meanwhile (or is full): nothing to feed.
                    r.by_key.remove(&key);
                    return;
                }
                e.proxy = Some(id);
                id
            }
        };
        let pending = e.pending.take().unwrap_or_default();
        let room = e.room.clone();
        self.feed(&room, proxy, &snap.header);
        for p in &snap.gop {
            self.feed(&room, proxy, p);
        }
        if !snap.gop_valid {
            room.await_keyframe(proxy);
            self.send(wire::node_subject(node, "key"), wire::encode_target(stream, room_name));
        }
        let mut last = seq;
        for (q, p) in pending {
            if q <= last {
                continue;
            }
            if q != last + 1 {
                // Lost while waiting (pending overflowed): same rule as any gap.
                room.await_keyframe(proxy);
            }
            last = q;
            self.feed(&room, proxy, &p);
        }
        e.last_seq = last;
        r.by_proxy.insert(proxy, key.clone());
    }

    /// Answers other nodes' `sync` (late-join state) and `key` (keyframe) requests.
    async fn inbox_loop(self: Arc<Self>) {
        let subject = wire::node_subject(self.node, "*");
        let mut sub = match self.client.subscribe(subject).await {
            Ok(s) => s,
            Err(e) => return tracing::error!("NATS subscribe to own inbox: {e}"),
        };
        while let Some(msg) = sub.next().await {
            let Ok((stream, room_name)) = wire::decode_target(&msg.payload) else {
                self.metrics.malformed.fetch_add(1, Relaxed);
                continue;
            };
            let room = self.relay.room(room_name);
            if msg.subject.ends_with(".sync") {
                let Some(reply) = msg.reply else { continue };
                let snap = room.as_ref().zip(self.link()).and_then(|(room, l)| l.snapshot(room, stream));
                let body = wire::encode_snapshot(snap.as_ref().map(|(q, s)| (*q, s)));
                if let Err(e) = self.client.publish(reply, body).await {
                    tracing::debug!("sync reply: {e}");
                }
            } else if let Some(room) = room {
                room.viewer_keyframe_request(stream, Instant::now(), &self.relay.metrics);
            }
        }
    }

    /// Says this node is alive, hears the others, and ends the streams of nodes gone silent.
    async fn heartbeat_loop(self: Arc<Self>) {
        let mut sub = match self.client.subscribe(wire::heartbeat_subject()).await {
            Ok(s) => s,
            Err(e) => return tracing::error!("NATS subscribe to heartbeats: {e}"),
        };
        let mut tick = tokio::time::interval(HEARTBEAT);
        loop {
            tokio::select! {
                msg = sub.next() => {
                    let Some(msg) = msg else { return };
                    if let Ok(node) = wire::decode_heartbeat(&msg.payload) {
                        lock(&self.heard).insert(node, Instant::now());
                    }
                }
                _ = tick.tick() => {
                    self.send(wire::heartbeat_subject(), wire::encode_heartbeat(self.node));
                    self.reap();
                }
            }
        }
    }

    fn reap(&self) {
        let now = Instant::now();
        let dead: Vec<NodeId> = {
            let mut heard = lock(&self.heard);
            let dead = heard
                .iter()
                .filter(|(_, t)| now.duration_since(**t) > NODE_TIMEOUT)
                .map(|(n, _)| *n)
                .collect();
            heard.retain(|_, t| now.duration_since(*t) <= NODE_TIMEOUT);
            dead
        };
        if dead.is_empty() {
            return;
        }
        let mut r = lock(&self.remotes);
        let gone: Vec<Key> = r.by_key.keys().filter(|k| dead.contains(&k.1)).cloned().collect();
        for k in gone {
            tracing::info!(
                room = k.0,
                node = format!("{:016x}", k.1),
                stream = k.2,
                "remote node silent: stream ends"
            );
            self.metrics.node_timeouts.fetch_add(1, Relaxed);
            self.drop_remote(&mut r, &k);
        }
    }

    /// Reads what the rooms tell the stand-ins and forwards their keyframe
    /// requests to the owning nodes; the rest (welcome, joins) is for humans.
    async fn proxy_ctrl_loop(self: Arc<Self>, mut rx: mpsc::Receiver<Ctrl>) {
        while let Some(c) = rx.recv().await {
            // Most of it is presence (every local viewer's join): skip without parsing.
            let Ctrl::Text(t) = c else { continue };
            if !t.contains("keyframe_request") {
                continue;
            }
            let Ok(ServerMsg::KeyframeRequest { stream: proxy }) = serde_json::from_str(&t) else { continue };
            let key = lock(&self.remotes).by_proxy.get(&proxy).cloned();
            if let Some((room, node, stream)) = key {
                self.send(wire::node_subject(node, "key"), wire::encode_target(stream, &room));
            }
        }
    }
}
