//! Helpers shared by the relay's integration tests: a relay on a loopback
//! port, clients, and packets.
#![allow(dead_code)]

use client::{Event, Target, WsStream, next_event};
use fap::packet::{FramePacket, Packet, Start, StreamHeader};
use futures_util::SinkExt;
use server::control::ServerMsg;
use server::token::Role;
use server::{Config, Relay};
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;
use tokio_tungstenite::tungstenite::Message;

/// The end of a stream.
pub const END: Packet = Packet::End { seq: 0, frames: 0 };

/// A relay serving on a loopback port in this process.
pub struct Running {
    pub addr: SocketAddr,
    pub relay: Arc<Relay>,
    pub stop: Option<oneshot::Sender<()>>,
    pub task: JoinHandle<Result<(), server::ServeError>>,
}

pub async fn start(config: Config) -> Running {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let relay = Arc::new(Relay::new(config));
    let (tx, rx) = oneshot::channel::<()>();
    let task = tokio::spawn(server::serve(listener, relay.clone(), async move {
        let _ = rx.await;
    }));
    Running { addr, relay, stop: Some(tx), task }
}

pub fn target(addr: SocketAddr, room: &str, role: Role) -> Target {
    Target {
        server: format!("ws://{addr}"),
        room: room.into(),
        token: None,
        role: Some(role),
        name: None,
        ca: None,
    }
}

pub fn header() -> Packet {
    Packet::Header(StreamHeader {
        fps: 30.0,
        width: 320,
        height: 240,
        epoch_us: 1_000_000,
        codec: vec![9; 40],
        audio: None,
    })
}

pub fn frame(seq: u32, intra: bool, payload: usize) -> Packet {
    Packet::Frame(FramePacket {
        seq: (seq % 32) as u8,
        start: if intra { Start::Intra(seq) } else { Start::After(0) },
        face_lost: false,
        count: 1,
        payload: (0..payload).map(|i| (i as u32 ^ seq) as u8).collect(),
    })
}

/// Next meaningful event, skipping pings.
pub async fn next(ws: &mut WsStream) -> Event {
    next_event(ws, Duration::from_secs(20)).await.unwrap().expect("no event within 20 s")
}

/// Reads until the welcome; returns own id.
pub async fn welcome(ws: &mut WsStream) -> u32 {
    match next(ws).await {
        Event::Control(ServerMsg::Welcome { id, .. }) => id,
        e => panic!("expected welcome, got {e:?}"),
    }
}

/// Collects raw packets of any stream until its End (or stream_ended).
pub async fn collect_until_end(ws: &mut WsStream) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    loop {
        match next(ws).await {
            Event::Packet { packet: Packet::End { .. }, raw, .. } => {
                out.push(raw);
                return out;
            }
            Event::Packet { raw, .. } => out.push(raw),
            Event::Control(ServerMsg::StreamEnded { .. }) => return out,
            Event::Closed { code, reason } => panic!("closed early: {code:?} {reason}"),
            Event::Control(_) => {}
        }
    }
}

pub async fn send(ws: &mut WsStream, p: &Packet) {
    ws.send(Message::binary(p.encode())).await.unwrap();
}

pub async fn closed(ws: &mut WsStream) -> (Option<u16>, String) {
    loop {
        if let Event::Closed { code, reason } = next(ws).await {
            return (code, reason);
        }
    }
}

/// A GET with extra headers; the HTTP status and body.
pub async fn http(addr: SocketAddr, path: &str, headers: &[(&str, &str)]) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let extra: String = headers.iter().map(|(k, v)| format!("{k}: {v}\r\n")).collect();
    let req = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\n{extra}Connection: close\r\n\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await.unwrap();
    let text = String::from_utf8_lossy(&buf).to_string();
    let status = text.split(' ').nth(1).and_then(|c| c.parse().ok()).unwrap_or(0);
    (status, text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default())
}

/// A call that must not notice an attack next to it: one publisher and one
/// viewer in `room`. It publishes half its packets before the attack
/// ([`Call::start`]) and the rest after ([`Call::finish`]), which checks that
/// the viewer got every packet, bit-identical and in order.
pub struct Call {
    pub publisher: WsStream,
    pub viewer: WsStream,
    /// The publisher's stream id.
    pub stream: u32,
    sent: Vec<Packet>,
}

impl Call {
    /// Connects both (with `token` if the relay wants one) and publishes the header and 20 frames.
    pub async fn start(addr: SocketAddr, room: &str, token: Option<String>) -> Call {
        let mut t = target(addr, room, Role::View);
        t.token = token.clone();
        let mut viewer = client::connect(&t).await.unwrap();
        welcome(&mut viewer).await;
        t.role = Some(Role::Publish);
        let mut publisher = client::connect(&t).await.unwrap();
        let stream = welcome(&mut publisher).await;
        let mut sent = vec![header()];
        sent.extend((0..20).map(|i| frame(i, i.is_multiple_of(10), 24)));
        for p in &sent {
            send(&mut publisher, p).await;
        }
        Call { publisher, viewer, stream, sent }
    }

    /// Publishes 20 more frames and the End; asserts the viewer received all of it.
    pub async fn finish(mut self) {
        let more: Vec<Packet> = (20..40).map(|i| frame(i, i.is_multiple_of(10), 24)).chain([END]).collect();
        for p in &more {
            send(&mut self.publisher, p).await;
        }
        self.sent.extend(more);
        let want: Vec<Vec<u8>> = self.sent.iter().map(Packet::encode).collect();
        // Only this call's stream: an attacker in the same room may publish too.
        let mut got = Vec::new();
        loop {
            match next(&mut self.viewer).await {
                Event::Packet { stream, packet, raw } if stream == self.stream => {
                    got.push(raw);
                    if matches!(packet, Packet::End { .. }) {
                        break;
                    }
                }
                Event::Closed { code, reason } => panic!("the call's viewer was closed: {code:?} {reason}"),
                _ => {}
            }
        }
        // Counts first: a mismatch of thousands of bytes is unreadable.
        assert_eq!(got.len(), want.len(), "the call next to the attack lost packets");
        assert!(got == want, "the call next to the attack got altered packets");
    }
}
