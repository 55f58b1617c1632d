//! One room: its participants, their queues, and its streams with the state a
//! late joiner needs. The fan-out and the backpressure policy live here.
//!
//! Everything here is synchronous and non-blocking (`try_send` only), so a
//! publisher's packet is fanned out in one short critical section whatever
//! its viewers are doing.

use crate::config::Limits;
use crate::control::{ConnId, ParticipantInfo, STREAM_PREFIX, ServerMsg, StreamInfo, frame_packet};
use crate::metrics::Metrics;
use crate::token::Role;
use axum::body::Bytes;
use fap::packet::Packet;
use serde::Serialize;
use std::collections::HashMap;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::sync::mpsc::{self, error::TrySendError};

/// Keyframe requests to one publisher are spaced at least this far apart, so a
/// crowd of lagging viewers does not turn its stream into all I-frames.
const KEYFRAME_REQUEST_SPACING: Duration = Duration::from_millis(250);

/// Queue slots an audio packet leaves free for a viewer that lags on the
/// face: its resync (header, keyframe pieces, I packet) must still fit.
const AUDIO_HEADROOM: usize = 3;

/// What a media-queue entry carries.
#[derive(Debug, Clone)]
pub enum Payload {
    /// Stream id prefix + the publisher's packet bytes (shared, not copied, across viewers).
    Packet(Bytes),
    /// A stream-lifecycle control message (`stream_started`, `stream_ended`, `face_lost`) that
    /// must stay in order with the packets around it.
    Text(Arc<str>),
}

/// An entry of a viewer's media queue.
#[derive(Debug, Clone)]
pub struct Media {
    /// Packet or in-order control text.
    pub payload: Payload,
    /// When the relay received it, for the latency histogram.
    pub arrived: Instant,
}

impl Media {
    fn packet(data: &Bytes, arrived: Instant) -> Self {
        Self { payload: Payload::Packet(data.clone()), arrived }
    }
}

/// A control item waiting in a connection's control queue.
#[derive(Debug, Clone, PartialEq)]
pub enum Ctrl {
    /// JSON text message.
    Text(String),
    /// Websocket ping (keeps idle viewers' pongs flowing).
    Ping,
    /// Close frame, then stop writing.
    Close(u16, String),
}

/// The sending ends of one connection's two queues.
#[derive(Debug, Clone)]
pub struct MemberHandle {
    /// Bounded media queue; full means the viewer lags.
    pub media: mpsc::Sender<Media>,
    /// Small control queue, drained before media.
    pub ctrl: mpsc::Sender<Ctrl>,
}

/// Why a publisher's packet was refused.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum PublishError {
    /// A frame arrived before any stream header.
    #[error("frame packet before a stream header")]
    FrameBeforeHeader,
}

#[derive(Debug, Clone, Copy)]
struct Lag {
    /// The stream header was also lost and must precede the next I-frame.
    need_header: bool,
}

struct Member {
    info: ParticipantInfo,
    handle: MemberHandle,
    /// Streams this member lags on: it gets nothing of them until their next I-frame.
    lag: HashMap<ConnId, Lag>,
    /// A stand-in for a publisher on another node (`cluster`): it feeds the room but takes no media.
    remote: bool,
}

impl Stream {
    /// What a (re)joining viewer needs after the header, before the I packet:
    /// the keyframe pieces, then the patch bank.
    fn pictures(&self) -> impl Iterator<Item = &Bytes> {
        self.keyframe.iter().chain(self.patches.iter().flatten())
    }

    fn picture_count(&self) -> usize {
        self.keyframe.len() + self.patches.iter().flatten().count()
    }
}

struct Stream {
    info: StreamInfo,
    header: Option<Bytes>,
    /// Keyframe image pieces since the header, replayed right after it.
    keyframe: Vec<Bytes>,
    keyframe_bytes: usize,
    /// The last appearance patch of every bank slot since the header (at most
    /// 16 of ~1 kB), replayed after the keyframe pieces: a late joiner's bank
    /// then equals everyone else's.
    patches: Vec<Option<Bytes>>,
    /// Packets since (and including) the last I-frame, replayed to late joiners.
    gop: Vec<Bytes>,
    gop_bytes: usize,
    /// `gop` is complete from an I-frame (false after overflow: joiners wait for the next one).
    gop_valid: bool,
    face_lost: bool,
    last_keyframe_request: Option<Instant>,
    packets: u64,
    bytes: u64,
}

#[derive(Default)]
struct Inner {
    members: HashMap<ConnId, Member>,
    streams: HashMap<ConnId, Stream>,
}

/// A stream's late-join state, for a node that joins it through the cluster.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// Publisher's display name.
    pub name: String,
    /// The stream header packet.
    pub header: Bytes,
    /// Packets since (and including) the last I-frame; empty unless `gop_valid`.
    pub gop: Vec<Bytes>,
    /// False when the replay overflowed: joiners wait for the next I-frame.
    pub gop_valid: bool,
}

/// Per-stream figures for `/rooms`.
#[derive(Debug, Clone, Serialize)]
pub struct StreamStats {
    /// Stream facts.
    #[serde(flatten)]
    pub info: StreamInfo,
    /// Packets received.
    pub packets: u64,
    /// Bytes received.
    pub bytes: u64,
    /// Packets held for late joiners.
    pub resync_packets: usize,
}

/// Per-participant figures for `/rooms`.
#[derive(Debug, Clone, Serialize)]
pub struct ParticipantStats {
    /// Who.
    #[serde(flatten)]
    pub info: ParticipantInfo,
    /// Packets waiting in its media queue (bounded by the viewer queue limit).
    pub queued: usize,
    /// Streams it currently lags on.
    pub lagging: usize,
}

/// A room as `/rooms` shows it.
#[derive(Debug, Clone, Serialize)]
pub struct RoomStats {
    /// Room name.
    pub name: String,
    /// Participants.
    pub participants: Vec<ParticipantStats>,
    /// Live streams.
    pub streams: Vec<StreamStats>,
}

/// A room of the relay.
pub struct Room {
    name: String,
    inner: Mutex<Inner>,
}

fn send_ctrl(h: &MemberHandle, c: Ctrl, m: &Metrics) {
    if h.ctrl.try_send(c).is_err() {
        m.control_drops.fetch_add(1, Relaxed);
    }
}

/// Sends lifecycle text in order with the media; if the media queue is full the
/// viewer is lagging anyway, and the control queue at least gets it there.
fn send_in_order(h: &MemberHandle, text: &Arc<str>, now: Instant, m: &Metrics) {
    let item = Media { payload: Payload::Text(text.clone()), arrived: now };
    if let Err(TrySendError::Full(_)) = h.media.try_send(item) {
        send_ctrl(h, Ctrl::Text(text.to_string()), m);
    }
}

fn stream_info(id: ConnId, name: &str, p: &Packet) -> StreamInfo {
    match p {
        Packet::Header(h) => {
            StreamInfo { id, name: name.to_string(), fps: h.fps, width: h.width, height: h.height }
        }
        _ => StreamInfo { id, name: name.to_string(), fps: 0.0, width: 0, height: 0 },
    }
}

impl Room {
    /// An empty room.
    pub fn new(name: &str) -> Self {
        Self { name: name.to_string(), inner: Mutex::new(Inner::default()) }
    }

    /// Room name.
    pub fn name(&self) -> &str {
        &self.name
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        // A panic elsewhere must not take the whole room down with it.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Participants now in the room.
    pub fn len(&self) -> usize {
        self.lock().members.len()
    }

    /// True when nobody is left.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Live streams in the room.
    pub fn stream_count(&self) -> usize {
        self.lock().streams.len()
    }

    /// Adds a participant: queues its welcome, tells the others, and replays every
    /// stream from its last I-frame (header first) into its media queue.
    pub fn join(&self, info: ParticipantInfo, handle: MemberHandle, now: Instant, m: &Metrics) {
        self.admit(info, handle, now, m, false);
    }

    /// Adds the stand-in of a publisher on another node: the others see it as a
    /// publisher, its stream is fed by the cluster bridge, and media never goes to it.
    pub fn join_remote(&self, info: ParticipantInfo, handle: MemberHandle, now: Instant, m: &Metrics) {
        self.admit(info, handle, now, m, true);
    }

    fn admit(&self, info: ParticipantInfo, handle: MemberHandle, now: Instant, m: &Metrics, remote: bool) {
        let mut g = self.lock();
        let inner = &mut *g;
        let welcome = ServerMsg::Welcome {
            id: info.id,
            room: self.name.clone(),
            role: info.role,
            streams: inner.streams.values().filter(|s| s.header.is_some()).map(|s| s.info.clone()).collect(),
            // Viewers hear only about publishers: in a room of thousands of viewers,
            // telling everyone about everyone would be quadratic in time and memory.
            participants: inner
                .members
                .values()
                .filter(|x| info.role == Role::Publish || x.info.role == Role::Publish)
                .map(|x| x.info.clone())
                .collect(),
            viewers: inner.members.values().filter(|x| x.info.role == Role::View).count(),
        };
        send_ctrl(&handle, Ctrl::Text(welcome.to_json()), m);
        let joined = Ctrl::Text(ServerMsg::Joined(info.clone()).to_json());
        for other in inner.members.values() {
            if info.role == Role::Publish || other.info.role == Role::Publish {
                send_ctrl(&other.handle, joined.clone(), m);
            }
        }
        let mut member = Member { info, handle, lag: HashMap::new(), remote };
        for s in inner.streams.values_mut().filter(|_| !remote) {
            let Some(header) = s.header.clone() else { continue };
            let mut ok = member.handle.media.try_send(Media::packet(&header, now)).is_ok();
            let mut lag = Lag { need_header: !ok };
            for k in s.pictures() {
                if !ok {
                    break;
                }
                ok = member.handle.media.try_send(Media::packet(k, now)).is_ok();
                lag.need_header = !ok;
            }
            if ok && s.gop_valid {
                for p in &s.gop {
                    ok = member.handle.media.try_send(Media::packet(p, now)).is_ok();
                    if !ok {
                        break;
                    }
                }
                if ok {
                    continue;
                }
                lag.need_header = false;
            }
            // Not replayable from here: wait for the next I-frame, and ask for one now.
            member.lag.insert(s.info.id, lag);
            if let Some(p) = inner.members.get(&s.info.id) {
                request_keyframe(s, &p.handle, now, m);
            }
        }
        inner.members.insert(member.info.id, member);
    }

    /// Removes a participant and its stream; tells the others. Returns how many remain.
    pub fn leave(&self, id: ConnId, m: &Metrics) -> usize {
        let mut g = self.lock();
        let role = g.members.remove(&id).map(|x| x.info.role);
        let ended = g.streams.remove(&id).is_some();
        let t: Arc<str> = ServerMsg::StreamEnded { stream: id }.to_json().into();
        for other in g.members.values_mut() {
            if ended {
                send_in_order(&other.handle, &t, Instant::now(), m);
            }
            if other.lag.remove(&id).is_some()
                || role == Some(Role::Publish)
                || other.info.role == Role::Publish
            {
                send_ctrl(&other.handle, Ctrl::Text(ServerMsg::Left { id }.to_json()), m);
            }
        }
        g.members.len()
    }

    /// Participants connected to this node (not the stand-ins of remote publishers):
    /// when none are left, the room has no reason to exist here.
    pub fn local_len(&self) -> usize {
        self.lock().members.values().filter(|x| !x.remote).count()
    }

    /// What a late joiner on another node needs of `stream`: its header, the
    /// packets since its last I-frame, all as the publisher sent them (no stream
    /// id prefix). `None` if the stream has not sent a header.
    pub fn snapshot(&self, stream: ConnId) -> Option<Snapshot> {
        let g = self.lock();
        let s = g.streams.get(&stream)?;
        let raw = |b: &Bytes| b.slice(STREAM_PREFIX.min(b.len())..);
        Some(Snapshot {
            name: s.info.name.clone(),
            header: raw(s.header.as_ref()?),
            gop: if s.gop_valid { s.gop.iter().map(raw).collect() } else { Vec::new() },
            gop_valid: s.gop_valid,
        })
    }

    /// Puts every viewer of `stream` on this node in the lagging state and drops the
    /// replay: packets of it were lost upstream (a gap on the cluster bus), so
    /// nobody may get P-frames until the next I-frame, exactly as for one lagging viewer.
    pub fn await_keyframe(&self, stream: ConnId) {
        let mut g = self.lock();
        let inner = &mut *g;
        if let Some(s) = inner.streams.get_mut(&stream) {
            s.gop.clear();
            s.gop_bytes = 0;
            s.gop_valid = false;
        }
        for (id, v) in inner.members.iter_mut() {
            if *id != stream && !v.remote {
                v.lag.entry(stream).or_insert(Lag { need_header: false });
            }
        }
    }

    /// Lists live streams other than `id`'s own.
    pub fn streams_for(&self, id: ConnId) -> Vec<StreamInfo> {
        let g = self.lock();
        g.streams.values().filter(|s| s.info.id != id && s.header.is_some()).map(|s| s.info.clone()).collect()
    }

    /// A viewer asks a stream's publisher for an I-frame (rate-limited). False if no such stream.
    pub fn viewer_keyframe_request(&self, stream: ConnId, now: Instant, m: &Metrics) -> bool {
        let mut g = self.lock();
        let inner = &mut *g;
        match (inner.streams.get_mut(&stream), inner.members.get(&stream)) {
            (Some(s), Some(p)) => {
                request_keyframe(s, &p.handle, now, m);
                true
            }
            _ => false,
        }
    }

    /// Takes one packet from publisher `from` (already decoded as `packet`, `raw`
    /// its exact bytes) and fans it out to everyone else in the room.
    pub fn publish(
        &self,
        from: ConnId,
        packet: &Packet,
        raw: &[u8],
        now: Instant,
        limits: &Limits,
        m: &Metrics,
    ) -> Result<(), PublishError> {
        let data = Bytes::from(frame_packet(from, raw));
        let mut g = self.lock();
        let inner = &mut *g;
        let name = inner.members.get(&from).map(|x| x.info.name.clone()).unwrap_or_default();
        match packet {
            Packet::Header(_) => {
                let info = stream_info(from, &name, packet);
                let s = inner.streams.entry(from).or_insert_with(|| Stream {
                    info: info.clone(),
                    header: None,
                    keyframe: Vec::new(),
                    keyframe_bytes: 0,
                    patches: Vec::new(),
                    gop: Vec::new(),
                    gop_bytes: 0,
                    gop_valid: true,
                    face_lost: false,
                    last_keyframe_request: None,
                    packets: 0,
                    bytes: 0,
                });
                s.info = info.clone();
                s.header = Some(data.clone());
                s.keyframe.clear();
                s.keyframe_bytes = 0;
                s.patches.clear();
                s.gop.clear();
                s.gop_bytes = 0;
                s.gop_valid = true;
                s.packets += 1;
                s.bytes += raw.len() as u64;
                let started: Arc<str> = ServerMsg::StreamStarted(info).to_json().into();
                for (id, v) in inner.members.iter_mut() {
                    if *id == from {
                        continue;
                    }
                    send_in_order(&v.handle, &started, now, m);
                    let sent = deliver(v, &data, now, m);
                    match v.lag.get_mut(&from) {
                        Some(l) => l.need_header = !sent,
                        None if !sent => {
                            v.lag.insert(from, Lag { need_header: true });
                        }
                        None => {}
                    }
                }
            }
            Packet::Keyframe(_) => {
                let Some(s) = inner.streams.get_mut(&from).filter(|s| s.header.is_some()) else {
                    return Err(PublishError::FrameBeforeHeader);
                };
                s.packets += 1;
                s.bytes += raw.len() as u64;
                // Bounded replay state: a publisher resending its image forever starts over.
                if s.keyframe_bytes + data.len() > 2 * fap::packet::MAX_KEYFRAME as usize {
                    s.keyframe.clear();
                    s.keyframe_bytes = 0;
                }
                s.keyframe_bytes += data.len();
                s.keyframe.push(data.clone());
                for (id, v) in inner.members.iter() {
                    // Lagging viewers get the pieces with the header when they resync.
                    if *id != from && !v.lag.contains_key(&from) {
                        deliver(v, &data, now, m);
                    }
                }
            }
            Packet::Patch(p) => {
                let Some(s) = inner.streams.get_mut(&from).filter(|s| s.header.is_some()) else {
                    return Err(PublishError::FrameBeforeHeader);
                };
                s.packets += 1;
                s.bytes += raw.len() as u64;
                // Packet::decode bounds the slot, so the bank stays bounded.
                let slot = usize::from(p.slot);
                if s.patches.len() <= slot {
                    s.patches.resize(slot + 1, None);
                }
                s.patches[slot] = Some(data.clone());
                for (id, v) in inner.members.iter() {
                    // Lagging viewers get the bank with the header when they resync.
                    if *id != from && !v.lag.contains_key(&from) {
                        deliver(v, &data, now, m);
                    }
                }
            }
            Packet::Frame(_) | Packet::KeepAlive { .. } => {
                let Some(s) = inner.streams.get_mut(&from).filter(|s| s.header.is_some()) else {
                    return Err(PublishError::FrameBeforeHeader);
                };
                s.packets += 1;
                s.bytes += raw.len() as u64;
                // Keep-alives travel like P packets: a late joiner's frame numbering needs them.
                let (intra, lost) = match packet {
                    Packet::Frame(f) => (f.is_intra(), f.face_lost),
                    _ => (false, s.face_lost),
                };
                if lost != s.face_lost {
                    s.face_lost = lost;
                    let c: Arc<str> = ServerMsg::FaceLost { stream: from, lost }.to_json().into();
                    for (id, v) in inner.members.iter() {
                        if *id != from {
                            send_in_order(&v.handle, &c, now, m);
                        }
                    }
                }
                let mut want_keyframe = false;
                if intra {
                    s.gop.clear();
                    s.gop.push(data.clone());
                    s.gop_bytes = data.len();
                    s.gop_valid = true;
                } else if s.gop_valid {
                    if s.gop.len() >= limits.resync_packets || s.gop_bytes + data.len() > limits.resync_bytes
                    {
                        // Too long since an I-frame to keep replay state bounded: drop it
                        // and ask for a fresh I-frame instead.
                        s.gop.clear();
                        s.gop_bytes = 0;
                        s.gop_valid = false;
                        want_keyframe = true;
                    } else {
                        s.gop_bytes += data.len();
                        s.gop.push(data.clone());
                    }
                }
                for (id, v) in inner.members.iter_mut() {
                    if *id == from {
                        continue;
                    }
                    match v.lag.get(&from).copied() {
                        None => {
                            if !deliver(v, &data, now, m) {
                                v.lag.insert(from, Lag { need_header: false });
                                want_keyframe = true;
                            }
                        }
                        Some(_) if !intra => {
                            m.drops.fetch_add(1, Relaxed);
                        }
                        Some(lag) => {
                            let need = 1 + if lag.need_header { 1 + s.picture_count() } else { 0 };
                            if v.handle.media.capacity() >= need {
                                if lag.need_header
                                    && let Some(h) = &s.header
                                {
                                    deliver(v, h, now, m);
                                    for k in s.pictures() {
                                        deliver(v, k, now, m);
                                    }
                                }
                                deliver(v, &data, now, m);
                                v.lag.remove(&from);
                                m.resyncs.fetch_add(1, Relaxed);
                            } else {
                                m.drops.fetch_add(1, Relaxed);
                                want_keyframe = true;
                            }
                        }
                    }
                }
                if want_keyframe && let Some(p) = inner.members.get(&from) {
                    request_keyframe(s, &p.handle, now, m);
                }
            }
            Packet::Audio(_) => {
                let Some(s) = inner.streams.get_mut(&from).filter(|s| s.header.is_some()) else {
                    return Err(PublishError::FrameBeforeHeader);
                };
                s.packets += 1;
                s.bytes += raw.len() as u64;
                // The voice goes to everyone, lagging on the face or not, and is
                // never replayed: a joiner starts at the next packet. A full queue
                // loses this one packet only (Opus conceals a single loss). A viewer
                // waiting to resync keeps room for the header, keyframe and I packet.
                let headroom = AUDIO_HEADROOM + s.picture_count();
                for (id, v) in inner.members.iter() {
                    if *id == from {
                        continue;
                    }
                    match v.lag.get(&from) {
                        None => {
                            deliver(v, &data, now, m);
                        }
                        Some(l) if !l.need_header && v.handle.media.capacity() > headroom => {
                            deliver(v, &data, now, m);
                        }
                        Some(_) => {
                            m.drops.fetch_add(1, Relaxed);
                        }
                    }
                }
            }
            Packet::End { .. } => {
                if inner.streams.remove(&from).is_none() {
                    return Ok(());
                }
                let ended: Arc<str> = ServerMsg::StreamEnded { stream: from }.to_json().into();
                for (id, v) in inner.members.iter_mut() {
                    if *id == from {
                        continue;
                    }
                    if v.lag.remove(&from).is_none() {
                        deliver(v, &data, now, m);
                    }
                    send_in_order(&v.handle, &ended, now, m);
                }
            }
        }
        Ok(())
    }

    /// Figures for `/rooms`.
    pub fn stats(&self) -> RoomStats {
        let g = self.lock();
        let mut participants: Vec<ParticipantStats> = g
            .members
            .values()
            .map(|v| ParticipantStats {
                info: v.info.clone(),
                queued: v.handle.media.max_capacity() - v.handle.media.capacity(),
                lagging: v.lag.len(),
            })
            .collect();
        participants.sort_by_key(|p| p.info.id);
        let mut streams: Vec<StreamStats> = g
            .streams
            .values()
            .map(|s| StreamStats {
                info: s.info.clone(),
                packets: s.packets,
                bytes: s.bytes,
                resync_packets: s.gop.len(),
            })
            .collect();
        streams.sort_by_key(|s| s.info.id);
        RoomStats { name: self.name.clone(), participants, streams }
    }

    /// Whether participant `id` is a publisher (for tests and `/rooms`).
    pub fn role_of(&self, id: ConnId) -> Option<Role> {
        self.lock().members.get(&id).map(|v| v.info.role)
    }
}

/// Queues one packet for a member without waiting; false if its queue is full (or gone).
fn deliver(v: &Member, data: &Bytes, now: Instant, m: &Metrics) -> bool {
    if v.remote {
        return true;
    }
    match v.handle.media.try_send(Media::packet(data, now)) {
        Ok(()) => true,
        Err(TrySendError::Full(_)) => {
            m.drops.fetch_add(1, Relaxed);
            false
        }
        // The connection is closing; its leave() is on the way.
        Err(TrySendError::Closed(_)) => true,
    }
}

fn request_keyframe(s: &mut Stream, publisher: &MemberHandle, now: Instant, m: &Metrics) {
    if s.last_keyframe_request.is_some_and(|t| now.duration_since(t) < KEYFRAME_REQUEST_SPACING) {
        return;
    }
    s.last_keyframe_request = Some(now);
    m.keyframe_requests.fetch_add(1, Relaxed);
    send_ctrl(publisher, Ctrl::Text(ServerMsg::KeyframeRequest { stream: s.info.id }.to_json()), m);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::split_packet;
    use fap::packet::{FramePacket, Start, StreamHeader};

    fn member(
        id: ConnId,
        role: Role,
        q: usize,
    ) -> (ParticipantInfo, MemberHandle, mpsc::Receiver<Media>, mpsc::Receiver<Ctrl>) {
        let (mt, mr) = mpsc::channel(q);
        let (ct, cr) = mpsc::channel(64);
        (ParticipantInfo { id, name: format!("p{id}"), role }, MemberHandle { media: mt, ctrl: ct }, mr, cr)
    }

    fn header() -> Packet {
        Packet::Header(StreamHeader {
            fps: 25.0,
            width: 64,
            height: 48,
            epoch_us: 0,
            codec: vec![1, 2],
            audio: None,
        })
    }

    fn frame(seq: u32, intra: bool) -> Packet {
        Packet::Frame(FramePacket {
            seq: (seq % 32) as u8,
            start: if intra { Start::Intra(seq) } else { Start::After(0) },
            face_lost: false,
            count: 1,
            payload: vec![seq as u8],
        })
    }

    fn seqs(rx: &mut mpsc::Receiver<Media>) -> Vec<Option<u32>> {
        let mut out = Vec::new();
        while let Ok(x) = rx.try_recv() {
            let Payload::Packet(data) = x.payload else { continue };
            let (_, raw) = split_packet(&data).unwrap();
            out.push(match Packet::decode(raw).unwrap() {
                Packet::Frame(f) => Some(u32::from(f.seq)),
                _ => None,
            });
        }
        out
    }

    fn publish(r: &Room, from: ConnId, p: &Packet, l: &Limits, m: &Metrics) {
        r.publish(from, p, &p.encode(), Instant::now(), l, m).unwrap();
    }

    #[test]
    fn late_joiner_gets_header_and_packets_since_last_intra() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        publish(&r, 1, &header(), &l, &m);
        for i in 0..7 {
            publish(&r, 1, &frame(i, i.is_multiple_of(3)), &l, &m);
        }
        let (vi, vh, mut vm, _vc) = member(2, Role::View, 16);
        r.join(vi, vh, Instant::now(), &m);
        assert_eq!(seqs(&mut vm), vec![None, Some(6)]);
        publish(&r, 1, &frame(7, false), &l, &m);
        assert_eq!(seqs(&mut vm), vec![Some(7)]);
    }

    fn kinds(rx: &mut mpsc::Receiver<Media>) -> Vec<String> {
        let mut out = Vec::new();
        while let Ok(x) = rx.try_recv() {
            let Payload::Packet(data) = x.payload else { continue };
            let (_, raw) = split_packet(&data).unwrap();
            out.push(match Packet::decode(raw).unwrap() {
                Packet::Header(_) => "H".into(),
                Packet::Keyframe(k) => format!("K{}", k.offset),
                Packet::Frame(f) => format!("F{}", f.seq),
                Packet::KeepAlive { next, .. } => format!("A{next}"),
                Packet::Audio(a) => format!("V{}", a.index),
                Packet::Patch(p) => format!("P{}", p.slot),
                Packet::End { .. } => "E".into(),
            });
        }
        out
    }

    #[test]
    fn late_joiner_gets_the_keyframe_pieces_after_the_header_and_keepalives_in_order() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        publish(&r, 1, &header(), &l, &m);
        publish(&r, 1, &frame(0, true), &l, &m);
        for p in fap::packet::keyframe_packets(&[7; 2500], 1024) {
            publish(&r, 1, &p, &l, &m);
        }
        publish(&r, 1, &frame(1, false), &l, &m);
        publish(&r, 1, &Packet::KeepAlive { seq: 2, next: 40 }, &l, &m);
        publish(&r, 1, &frame(2, false), &l, &m);
        let (vi, vh, mut vm, _vc) = member(2, Role::View, 16);
        r.join(vi, vh, Instant::now(), &m);
        assert_eq!(kinds(&mut vm), ["H", "K0", "K1024", "K2048", "F0", "F1", "A40", "F2"]);
        // A new header forgets the old image.
        publish(&r, 1, &header(), &l, &m);
        let (vi, vh, mut vm, _vc) = member(3, Role::View, 16);
        r.join(vi, vh, Instant::now(), &m);
        assert_eq!(kinds(&mut vm), ["H"]);
    }

    fn patch(slot: u8, frame: u32) -> Packet {
        let region = fap::patch::PatchRegion::Mouth;
        let p = fap::patch::Patch::code(slot, region, frame, vec![], [0, 0], [2, 2], 4, 8, &[90; 4]);
        Packet::Patch(p.expect("a valid patch"))
    }

    #[test]
    fn late_joiner_gets_the_patch_bank_after_the_keyframe_one_per_slot() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        publish(&r, 1, &header(), &l, &m);
        publish(&r, 1, &frame(0, true), &l, &m);
        publish(&r, 1, &fap::packet::keyframe_packets(&[7; 100], 1024)[0], &l, &m);
        publish(&r, 1, &patch(3, 1), &l, &m);
        publish(&r, 1, &patch(0, 2), &l, &m);
        publish(&r, 1, &frame(1, false), &l, &m);
        publish(&r, 1, &patch(3, 4), &l, &m);
        let (vi, vh, mut vm, _vc) = member(2, Role::View, 16);
        r.join(vi, vh, Instant::now(), &m);
        assert_eq!(kinds(&mut vm), ["H", "K0", "P0", "P3", "F0", "F1"]);
        // A new header empties the bank.
        publish(&r, 1, &header(), &l, &m);
        let (vi, vh, mut vm, _vc) = member(3, Role::View, 16);
        r.join(vi, vh, Instant::now(), &m);
        assert_eq!(kinds(&mut vm), ["H"]);
    }

    #[test]
    fn lagging_viewer_drops_p_frames_until_intra_and_publisher_is_asked() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, mut pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        let (vi, vh, mut vm, _vc) = member(2, Role::View, 4);
        r.join(vi, vh, Instant::now(), &m);
        let (fi, fh, mut fm, _fc) = member(3, Role::View, 64);
        r.join(fi, fh, Instant::now(), &m);
        publish(&r, 1, &header(), &l, &m);
        for i in 0..6 {
            publish(&r, 1, &frame(i, i == 0), &l, &m);
        }
        // Queue of 4: stream_started, header, 0, 1 fit; 2..5 dropped.
        assert_eq!(m.drops.load(Relaxed), 4);
        assert_eq!(seqs(&mut vm), vec![None, Some(0), Some(1)]);
        publish(&r, 1, &frame(6, false), &l, &m);
        assert!(seqs(&mut vm).is_empty(), "P-frames stay dropped after the queue drains");
        publish(&r, 1, &frame(7, true), &l, &m);
        publish(&r, 1, &frame(8, false), &l, &m);
        assert_eq!(seqs(&mut vm), vec![Some(7), Some(8)]);
        assert_eq!(m.resyncs.load(Relaxed), 1);
        let mut fast = seqs(&mut fm);
        fast.remove(0);
        assert_eq!(fast, (0..9).map(Some).collect::<Vec<_>>(), "the fast viewer lost nothing");
        let mut asked = false;
        while let Ok(c) = pc.try_recv() {
            asked |= c == Ctrl::Text(r#"{"type":"keyframe_request","stream":1}"#.into());
        }
        assert!(asked);
    }

    fn voice(index: u32) -> Packet {
        Packet::Audio(fap::packet::AudioPacket { index, data: vec![0x0B; 20] })
    }

    #[test]
    fn voice_reaches_everyone_even_a_lagging_viewer_and_is_never_replayed() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        let (vi, vh, mut vm, _vc) = member(2, Role::View, 8);
        r.join(vi, vh, Instant::now(), &m);
        assert!(
            r.publish(1, &voice(0), &voice(0).encode(), Instant::now(), &l, &m).is_err(),
            "before a header"
        );
        publish(&r, 1, &header(), &l, &m);
        publish(&r, 1, &frame(0, true), &l, &m);
        publish(&r, 1, &voice(0), &l, &m);
        publish(&r, 1, &frame(1, false), &l, &m);
        publish(&r, 1, &voice(1), &l, &m);
        assert_eq!(kinds(&mut vm), ["H", "F0", "V0", "F1", "V1"]);
        // A late joiner gets the face from its I-frame but no old voice: it starts at the next packet.
        let (ji, jh, mut jm, _jc) = member(3, Role::View, 8);
        r.join(ji, jh, Instant::now(), &m);
        assert_eq!(kinds(&mut jm), ["H", "F0", "F1"]);
        publish(&r, 1, &voice(2), &l, &m);
        assert_eq!(kinds(&mut jm), ["V2"]);
        // Viewer 2 stops reading: its queue (8) fills, it lags on the face...
        for i in 2..12 {
            publish(&r, 1, &frame(i, false), &l, &m);
        }
        let _ = kinds(&mut jm);
        // ...it drains: P-frames stay dropped until the I-frame, the voice comes through.
        let _ = kinds(&mut vm);
        publish(&r, 1, &frame(12, false), &l, &m);
        publish(&r, 1, &voice(3), &l, &m);
        publish(&r, 1, &frame(13, false), &l, &m);
        publish(&r, 1, &voice(4), &l, &m);
        assert_eq!(kinds(&mut vm), ["V3", "V4"]);
        publish(&r, 1, &frame(14, true), &l, &m);
        publish(&r, 1, &voice(5), &l, &m);
        assert_eq!(kinds(&mut vm), ["F14", "V5"]);
        // When the queue is full, a voice packet is dropped alone: the viewer
        // does not lag on the face for it.
        for i in 15..23 {
            publish(&r, 1, &frame(i, false), &l, &m);
        }
        let _ = kinds(&mut jm);
        let drops = m.drops.load(Relaxed);
        publish(&r, 1, &voice(6), &l, &m);
        assert_eq!(m.drops.load(Relaxed), drops + 1, "one voice packet dropped for the full queue");
        let got = kinds(&mut vm);
        assert!(!got.contains(&"V6".to_string()), "{got:?}");
        assert_eq!(got.len(), 8);
        publish(&r, 1, &voice(7), &l, &m);
        publish(&r, 1, &frame(23, false), &l, &m);
        assert_eq!(kinds(&mut vm), ["V7", "F23"]);
    }

    #[test]
    fn replay_state_is_bounded() {
        let (r, m) = (Room::new("r"), Metrics::default());
        let l = Limits { resync_packets: 4, ..Limits::default() };
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        publish(&r, 1, &header(), &l, &m);
        for i in 0..10 {
            publish(&r, 1, &frame(i, i == 0), &l, &m);
        }
        assert!(r.stats().streams[0].resync_packets <= 4);
        let (vi, vh, mut vm, _vc) = member(2, Role::View, 16);
        r.join(vi, vh, Instant::now(), &m);
        assert_eq!(seqs(&mut vm), vec![None], "header only; waits for the next I-frame");
        publish(&r, 1, &frame(10, false), &l, &m);
        publish(&r, 1, &frame(11, true), &l, &m);
        assert_eq!(seqs(&mut vm), vec![Some(11)]);
    }

    #[test]
    fn remote_stand_in_feeds_the_room_but_takes_no_media() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        publish(&r, 1, &header(), &l, &m);
        publish(&r, 1, &frame(0, true), &l, &m);
        let (xi, xh, mut xm, _xc) = member(2, Role::Publish, 8);
        r.join_remote(xi, xh, Instant::now(), &m);
        let (vi, vh, mut vm, _vc) = member(3, Role::View, 8);
        r.join(vi, vh, Instant::now(), &m);
        assert_eq!(seqs(&mut vm), vec![None, Some(0)], "local viewer replayed as usual");
        publish(&r, 2, &header(), &l, &m);
        publish(&r, 2, &frame(5, true), &l, &m);
        publish(&r, 1, &frame(1, false), &l, &m);
        assert_eq!(seqs(&mut vm), vec![None, Some(5), Some(1)], "the stand-in's stream reaches viewers");
        assert!(xm.try_recv().is_err(), "the stand-in gets no media");
        assert_eq!((r.len(), r.local_len()), (3, 2));
        assert_eq!(m.drops.load(Relaxed), 0);
        assert_eq!(m.keyframe_requests.load(Relaxed), 0, "the stand-in never lags");
    }

    #[test]
    fn snapshot_is_the_late_join_state_without_prefix() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        assert!(r.snapshot(1).is_none());
        publish(&r, 1, &header(), &l, &m);
        for i in 0..4 {
            publish(&r, 1, &frame(i, i == 2), &l, &m);
        }
        let s = r.snapshot(1).unwrap();
        assert_eq!((s.name.as_str(), s.gop_valid), ("p1", true));
        assert_eq!(s.header.as_ref(), header().encode().as_slice());
        let gop: Vec<Vec<u8>> = s.gop.iter().map(|b| b.to_vec()).collect();
        assert_eq!(gop, vec![frame(2, true).encode(), frame(3, false).encode()]);
    }

    #[test]
    fn await_keyframe_holds_viewers_until_the_next_intra() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        let (vi, vh, mut vm, _vc) = member(2, Role::View, 8);
        r.join(vi, vh, Instant::now(), &m);
        publish(&r, 1, &header(), &l, &m);
        publish(&r, 1, &frame(0, true), &l, &m);
        r.await_keyframe(1);
        publish(&r, 1, &frame(3, false), &l, &m);
        publish(&r, 1, &frame(4, true), &l, &m);
        publish(&r, 1, &frame(5, false), &l, &m);
        assert_eq!(seqs(&mut vm), vec![None, Some(0), Some(4), Some(5)]);
        assert!(!r.snapshot(1).unwrap().gop.is_empty(), "replay valid again from the I-frame");
    }

    #[test]
    fn frame_before_header_is_refused() {
        let (r, l, m) = (Room::new("r"), Limits::default(), Metrics::default());
        let (pi, ph, _pm, _pc) = member(1, Role::Publish, 8);
        r.join(pi, ph, Instant::now(), &m);
        let p = frame(0, true);
        assert_eq!(
            r.publish(1, &p, &p.encode(), Instant::now(), &l, &m),
            Err(PublishError::FrameBeforeHeader)
        );
    }
}
