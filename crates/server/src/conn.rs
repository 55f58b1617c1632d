//! One websocket connection: a reader that enforces the rules and feeds the
//! room, and a writer that drains the connection's control and media queues.
//!
//! The two halves are separate tasks so that a viewer whose socket is full
//! only ever blocks its own writer; the room sees a full queue and drops.

use crate::control::{ClientMsg, ConnId, ParticipantInfo, ServerMsg, close};
use crate::metrics::Limit;
use crate::relay::Relay;
use crate::room::{Ctrl, Media, MemberHandle, Payload, Room};
use crate::token::Role;
use axum::body::Bytes;
use axum::extract::ws::{CloseFrame, Message, WebSocket};
use fap::packet::Packet;
use futures_util::stream::{SplitSink, SplitStream};
use futures_util::{SinkExt, StreamExt};
use std::sync::Arc;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::time::{Instant, sleep_until};

/// Control messages queued per connection; they are few (joins, requests), so a
/// full control queue means the peer is not reading at all.
const CTRL_QUEUE: usize = 64;

/// How long a closing connection may take to flush its close frame.
const CLOSE_GRACE: Duration = Duration::from_secs(2);

/// Why the relay ends a connection: close code, short error code, reason.
struct Closing {
    code: u16,
    kind: &'static str,
    reason: String,
}

impl Closing {
    fn new(code: u16, kind: &'static str, reason: impl Into<String>) -> Self {
        Self { code, kind, reason: reason.into() }
    }
}

/// Close reasons must fit a control frame (123 bytes).
fn clip_reason(s: &str) -> String {
    let mut end = s.len().min(120);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s[..end].to_string()
}

/// A token bucket: refills `rate` per second up to `burst`, starts full.
struct Bucket {
    rate: f64,
    burst: f64,
    tokens: f64,
    last: Instant,
}

impl Bucket {
    fn new(rate: u32, burst: u32) -> Self {
        let burst = f64::from(burst);
        Self { rate: f64::from(rate), burst, tokens: burst, last: Instant::now() }
    }

    /// Takes `n` if there are that many.
    fn take(&mut self, n: f64) -> bool {
        let now = Instant::now();
        self.tokens = (self.tokens + now.duration_since(self.last).as_secs_f64() * self.rate).min(self.burst);
        self.last = now;
        if self.tokens >= n {
            self.tokens -= n;
            true
        } else {
            false
        }
    }
}

/// A connection's rate limits: messages of each kind, and a publisher's bytes.
struct Rates {
    text: Bucket,
    packets: Bucket,
    bytes: Bucket,
}

impl Rates {
    fn new(l: &crate::config::Limits) -> Self {
        Self {
            // One second of burst for message counts; bytes get the keyframe burst.
            text: Bucket::new(l.max_text_per_sec, l.max_text_per_sec),
            packets: Bucket::new(l.max_packets_per_sec, l.max_packets_per_sec),
            bytes: Bucket::new(l.max_publish_bytes_per_sec, l.publish_burst_bytes),
        }
    }
}

/// Leaves the room when dropped: if the connection task panics, unwinding
/// still removes the member, so no ghost keeps its writer, its queue, its
/// room and its place under the limits.
struct Membership<'a> {
    relay: &'a Relay,
    room: Arc<Room>,
    id: ConnId,
}

impl Drop for Membership<'_> {
    fn drop(&mut self) {
        self.relay.leave(&self.room, self.id);
    }
}

struct Gauge<'a>(&'a Relay);

impl Drop for Gauge<'_> {
    fn drop(&mut self) {
        self.0.metrics.connections.fetch_sub(1, Relaxed);
    }
}

/// Serves one upgraded websocket until it closes.
/// `_permit` holds the connection's place under the connection caps until it ends.
pub async fn run(
    socket: WebSocket,
    relay: Arc<Relay>,
    room_name: String,
    role: Role,
    name: String,
    _permit: crate::admission::Permit,
) {
    let m = &relay.metrics;
    m.connections.fetch_add(1, Relaxed);
    m.connections_total.fetch_add(1, Relaxed);
    let _gauge = Gauge(&relay);
    let id = relay.next_id();
    let name = if name.is_empty() { format!("guest-{id}") } else { name };
    let (media_tx, media_rx) = mpsc::channel(relay.config.limits.viewer_queue.max(2));
    let (ctrl_tx, ctrl_rx) = mpsc::channel(CTRL_QUEUE);
    let (sink, mut stream) = socket.split();
    let mut writer = tokio::spawn(write_loop(sink, media_rx, ctrl_rx, relay.clone()));
    let mut shutdown = relay.shutdown_signal();

    let closing = if *shutdown.borrow() {
        Some(Closing::new(close::GOING_AWAY, "shutdown", "server shutting down"))
    } else {
        let info = ParticipantInfo { id, name, role };
        match relay.join(&room_name, info, MemberHandle { media: media_tx, ctrl: ctrl_tx.clone() }) {
            Err(e) => Some(Closing::new(close::TRY_AGAIN_LATER, "full", e.to_string())),
            Ok(room) => {
                tracing::debug!(id, room = %room_name, role = role.as_str(), "joined");
                let member = Membership { relay: &relay, room, id };
                let c = read_loop(&mut stream, &relay, &member.room, id, role, &ctrl_tx, &mut shutdown).await;
                drop(member);
                tracing::debug!(id, room = %room_name, reason = c.as_ref().map(|c| c.reason.as_str()), "left");
                c
            }
        }
    };
    if let Some(c) = closing {
        if matches!(c.code, close::INVALID_DATA | close::POLICY | close::TOO_BIG | close::PROTOCOL) {
            m.closes_policy.fetch_add(1, Relaxed);
            tracing::info!(id, room = %room_name, code = c.code, reason = %c.reason, "closing connection");
        }
        let reason = clip_reason(&c.reason);
        let err = ServerMsg::Error { code: c.kind.to_string(), message: reason.clone() };
        let _ = ctrl_tx.try_send(Ctrl::Text(err.to_json()));
        // The control queue may be full of unread messages; the close must still go out.
        let _ = tokio::time::timeout(CLOSE_GRACE, ctrl_tx.send(Ctrl::Close(c.code, reason))).await;
        // Finish the close handshake: read until the peer's close so the kernel does not
        // reset the connection over unread bytes and the peer gets to read our reason.
        let _ = tokio::time::timeout(CLOSE_GRACE, async {
            while let Some(Ok(msg)) = stream.next().await {
                if matches!(msg, Message::Close(_)) {
                    break;
                }
            }
        })
        .await;
    }
    drop(ctrl_tx);
    if tokio::time::timeout(CLOSE_GRACE, &mut writer).await.is_err() {
        writer.abort();
    }
}

async fn read_loop(
    stream: &mut SplitStream<WebSocket>,
    relay: &Relay,
    room: &Room,
    id: ConnId,
    role: Role,
    ctrl: &mpsc::Sender<Ctrl>,
    shutdown: &mut tokio::sync::watch::Receiver<bool>,
) -> Option<Closing> {
    let limits = &relay.config.limits;
    let idle = limits.idle_timeout;
    let mut deadline = Instant::now() + idle;
    let ping_every = (idle / 3).max(Duration::from_millis(10));
    let mut ping = tokio::time::interval_at(Instant::now() + ping_every, ping_every);
    let mut rates = Rates::new(limits);
    loop {
        tokio::select! {
            msg = stream.next() => {
                let msg = match msg {
                    None => return None,
                    Some(Ok(msg)) => msg,
                    Some(Err(e)) => return Some(classify(relay, &e.to_string())),
                };
                deadline = Instant::now() + idle;
                match msg {
                    Message::Binary(b) => {
                        if let Err(c) = publish(relay, room, id, role, &mut rates, &b) {
                            return Some(c);
                        }
                    }
                    Message::Text(t) => {
                        if !rates.text.take(1.0) {
                            relay.metrics.hit(Limit::TextRate);
                            return Some(Closing::new(
                                close::POLICY,
                                "rate_limit",
                                format!("rate limit: more than {} control messages/s", limits.max_text_per_sec),
                            ));
                        }
                        if let Err(c) = on_text(relay, room, id, ctrl, t.as_str()) {
                            return Some(c);
                        }
                    }
                    Message::Close(_) => return None,
                    Message::Ping(_) | Message::Pong(_) => {}
                }
            }
            _ = sleep_until(deadline) => {
                return Some(Closing::new(
                    close::GOING_AWAY,
                    "idle_timeout",
                    format!("idle timeout: nothing received for {} s", idle.as_secs_f64()),
                ));
            }
            _ = ping.tick() => {
                let _ = ctrl.try_send(Ctrl::Ping);
            }
            _ = shutdown.wait_for(|down| *down) => {
                return Some(Closing::new(close::GOING_AWAY, "shutdown", "server shutting down"));
            }
        }
    }
}

/// Maps a websocket read error to a close: oversize messages get 1009, the rest 1002.
fn classify(relay: &Relay, err: &str) -> Closing {
    if err.contains("too long") || err.contains("Space limit") {
        relay.metrics.hit(Limit::MessageSize);
        let limit = relay.config.limits.max_message_bytes;
        Closing::new(close::TOO_BIG, "too_big", format!("message too big: limit is {limit} bytes"))
    } else {
        Closing::new(close::PROTOCOL, "protocol", format!("websocket protocol error: {err}"))
    }
}

/// What handling one message yields: carry on, or close with a reason.
type Step = Result<(), Closing>;

fn publish(relay: &Relay, room: &Room, id: ConnId, role: Role, rates: &mut Rates, b: &[u8]) -> Step {
    let m = &relay.metrics;
    let limits = &relay.config.limits;
    if role == Role::View {
        return Err(Closing::new(close::POLICY, "not_publisher", "this connection may only view"));
    }
    if !rates.packets.take(1.0) {
        m.hit(Limit::PacketRate);
        return Err(Closing::new(
            close::POLICY,
            "rate_limit",
            format!("rate limit: more than {} packets/s", limits.max_packets_per_sec),
        ));
    }
    if !rates.bytes.take(b.len() as f64) {
        m.hit(Limit::ByteRate);
        return Err(Closing::new(
            close::POLICY,
            "rate_limit",
            format!(
                "rate limit: more than {} bytes/s (burst {} bytes)",
                limits.max_publish_bytes_per_sec, limits.publish_burst_bytes
            ),
        ));
    }
    let malformed = |e: fap::packet::PacketError| {
        Closing::new(close::INVALID_DATA, "malformed_packet", format!("malformed packet: {e}"))
    };
    // A message may hold audio packets before its last packet (proto/SPEC.md
    // §4.7); each part is relayed as a packet of its own.
    let parts = fap::packet::split_message(b).map_err(malformed)?;
    let packets =
        parts.iter().map(|p| Packet::decode(p)).collect::<Result<Vec<_>, _>>().map_err(malformed)?;
    let now = std::time::Instant::now();
    for (packet, raw) in packets.iter().zip(parts) {
        m.packets_in.fetch_add(1, Relaxed);
        m.bytes_in.fetch_add(raw.len() as u64, Relaxed);
        relay
            .publish(room, id, packet, raw, now)
            .map_err(|e| Closing::new(close::POLICY, "protocol", e.to_string()))?;
    }
    Ok(())
}

fn on_text(relay: &Relay, room: &Room, id: ConnId, ctrl: &mpsc::Sender<Ctrl>, t: &str) -> Step {
    let m = &relay.metrics;
    if let Some(hook) = &relay.config.fault_hook {
        (hook.0)(t);
    }
    let msg = serde_json::from_str::<ClientMsg>(t).map_err(|e| {
        Closing::new(close::INVALID_DATA, "malformed_control", format!("malformed control message: {e}"))
    })?;
    let reply = match msg {
        ClientMsg::List => Some(ServerMsg::Streams { streams: room.streams_for(id) }),
        ClientMsg::KeyframeRequest { stream } => {
            if room.viewer_keyframe_request(stream, std::time::Instant::now(), m) {
                None
            } else {
                Some(ServerMsg::Error {
                    code: "unknown_stream".into(),
                    message: format!("no stream {stream}"),
                })
            }
        }
    };
    if let Some(r) = reply
        && ctrl.try_send(Ctrl::Text(r.to_json())).is_err()
    {
        m.control_drops.fetch_add(1, Relaxed);
    }
    Ok(())
}

async fn write_loop(
    mut sink: SplitSink<WebSocket, Message>,
    mut media: mpsc::Receiver<Media>,
    mut ctrl: mpsc::Receiver<Ctrl>,
    relay: Arc<Relay>,
) {
    let m = &relay.metrics;
    loop {
        let msg = tokio::select! {
            biased;
            c = ctrl.recv() => match c {
                None => break,
                Some(Ctrl::Text(t)) => Message::Text(t.into()),
                Some(Ctrl::Ping) => Message::Ping(Bytes::new()),
                Some(Ctrl::Close(code, reason)) => {
                    let frame = CloseFrame { code, reason: reason.into() };
                    let _ = sink.send(Message::Close(Some(frame))).await;
                    return;
                }
            },
            Some(x) = media.recv() => match x.payload {
                Payload::Packet(data) => {
                    m.packets_out.fetch_add(1, Relaxed);
                    m.bytes_out.fetch_add(data.len() as u64, Relaxed);
                    m.observe_latency(x.arrived.elapsed());
                    Message::Binary(data)
                }
                Payload::Text(t) => Message::Text(t.to_string().into()),
            }
        };
        if sink.feed(msg).await.is_err() {
            return;
        }
        // Batch writes while more is queued; flush once the queues run dry.
        if media.is_empty() && ctrl.is_empty() && sink.flush().await.is_err() {
            return;
        }
    }
    let _ = sink.close().await;
}
