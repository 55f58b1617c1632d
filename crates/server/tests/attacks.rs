//! Attacks and faults against a real relay on a loopback port, one test each:
//! what the attacker sends, what the relay answers (HTTP status or close code),
//! and that a call in the same room ([`common::Call`]) loses nothing. The table
//! in `proto/CONTROL.md` ("Attacks and faults") is built from these tests.

mod common;

use client::{ClientError, Event, WsStream, control_message};
use common::*;
use fap::packet::{KeyframeChunk, Packet};
use futures_util::SinkExt;
use server::control::{ClientMsg, ServerMsg};
use server::metrics::Limit;
use server::token::{Claims, Role, mint, unix_now};
use server::{Config, Limits};
use tokio_tungstenite::tungstenite::Message;

const SECRET: &[u8] = b"attack-secret";

fn token(room: &str, role: Role, ttl_s: u64) -> String {
    mint(SECRET, &Claims { room: room.into(), role, exp: unix_now() + ttl_s }).unwrap()
}

fn secret_config() -> Config {
    Config { secret: Some(SECRET.to_vec()), ..Config::default() }
}

#[tokio::test]
async fn admin_routes_want_the_admin_token_when_rooms_want_tokens() {
    let s = start(Config { admin_token: Some("adm1n".into()), ..secret_config() }).await;
    let call = Call::start(s.addr, "r", Some(token("r", Role::Publish, 60))).await;
    for path in ["/rooms", "/metrics"] {
        let (st, body) = http(s.addr, path, &[]).await;
        assert_eq!(st, 401, "{path}: {body}");
        assert!(!body.contains("guest-"), "{path} leaks participants: {body}");
        assert_eq!(http(s.addr, path, &[("Authorization", "Bearer wrong")]).await.0, 401, "{path}");
        let (st, body) = http(s.addr, path, &[("Authorization", "Bearer adm1n")]).await;
        assert_eq!(st, 200, "{path}: {body}");
    }
    let (st, body) = http(s.addr, "/rooms", &[("Authorization", "Bearer adm1n")]).await;
    assert!(st == 200 && body.contains("guest-"), "{body}");
    assert_eq!(http(s.addr, "/healthz", &[]).await, (200, "ok\n".into()), "/healthz stays public");
    call.finish().await;
}

#[tokio::test]
async fn without_an_admin_token_the_admin_routes_live_on_the_admin_listener() {
    let s = start(secret_config()).await;
    let admin = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let admin_addr = admin.local_addr().unwrap();
    let admin_task = tokio::spawn(server::serve_admin(admin, s.relay.clone()));
    let call = Call::start(s.addr, "r", Some(token("r", Role::Publish, 60))).await;
    assert_eq!(http(s.addr, "/rooms", &[]).await.0, 401);
    assert_eq!(http(s.addr, "/metrics", &[("Authorization", "Bearer anything")]).await.0, 401);
    let (st, body) = http(admin_addr, "/rooms", &[]).await;
    assert!(st == 200 && body.contains("\"r\""), "{st} {body}");
    assert_eq!(http(admin_addr, "/metrics", &[]).await.0, 200);
    // The admin listener has no websocket route.
    assert_eq!(http(admin_addr, "/ws/r", &[]).await.0, 404);
    assert!(server::check_admin_bind("0.0.0.0:9000".parse().unwrap(), None).is_err());
    assert!(server::check_admin_bind("0.0.0.0:9000".parse().unwrap(), Some("t")).is_ok());
    call.finish().await;
    s.relay.begin_shutdown();
    admin_task.await.unwrap().unwrap();
}

#[tokio::test]
async fn a_panicking_connection_leaves_its_room_and_the_room_goes_on() {
    let hook = server::FaultHook(std::sync::Arc::new(|t: &str| {
        if t == "boom" {
            panic!("injected fault in a connection task");
        }
    }));
    let s = start(Config { fault_hook: Some(hook), ..Config::default() }).await;
    let call = Call::start(s.addr, "r", None).await;
    let mut victim = client::connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut victim).await;
    assert_eq!(s.relay.stats()[0].participants.len(), 3);
    victim.send(Message::text("boom")).await.unwrap();
    // Its socket is closed (the writer ends once the member is gone) ...
    closed(&mut victim).await;
    // ... and it is no longer a member, nor an open connection.
    let t0 = std::time::Instant::now();
    while s.relay.stats()[0].participants.len() != 2 {
        assert!(t0.elapsed().as_secs() < 10, "ghost member after a panic: {:?}", s.relay.stats());
        tokio::time::sleep(std::time::Duration::from_millis(10)).await;
    }
    let m = s.relay.render_metrics();
    assert_eq!(server::metrics::sample(&m, "salam_connections"), Some(2.0), "{m}");
    // The room still works: the call goes on and a newcomer joins it.
    let mut late = client::connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut late).await;
    call.finish().await;
}

/// The refusal of an upgrade: HTTP status and reason.
async fn refused(t: &client::Target) -> (u16, String) {
    match client::connect(t).await {
        Err(ClientError::Refused { status, body }) => (status, body),
        Err(e) => panic!("expected an HTTP refusal, got {e}"),
        Ok(_) => panic!("expected an HTTP refusal, got a connection"),
    }
}

fn hits(s: &Running, l: Limit) -> f64 {
    server::metrics::limit_hits(&s.relay.render_metrics(), l).unwrap()
}

/// Sends `msgs` as fast as the socket takes them (until the relay closes it)
/// and asserts the close: 1008 with `reason` in its text.
async fn flood(ws: &mut WsStream, msgs: impl Iterator<Item = Message>, reason: &str) {
    for m in msgs {
        if ws.send(m).await.is_err() {
            break;
        }
    }
    let (code, got) = closed(ws).await;
    assert_eq!(code, Some(1008), "{got}");
    assert!(got.contains(reason), "{got}");
}

#[tokio::test]
async fn control_message_flood_is_closed_with_1008() {
    let s = start(Config::default()).await;
    let call = Call::start(s.addr, "r", None).await;
    let mut ws = client::connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut ws).await;
    flood(&mut ws, (0..200).map(|_| control_message(&ClientMsg::List)), "control messages/s").await;
    assert_eq!(hits(&s, Limit::TextRate), 1.0);
    call.finish().await;
}

#[tokio::test]
async fn packet_flood_is_closed_with_1008() {
    let s = start(Config::default()).await;
    let call = Call::start(s.addr, "r", None).await;
    let mut ws = client::connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut ws).await;
    send(&mut ws, &header()).await;
    flood(&mut ws, (0..1000).map(|i| Message::binary(frame(i, true, 4).encode())), "packets/s").await;
    assert_eq!(hits(&s, Limit::PacketRate), 1.0);
    call.finish().await;
}

#[tokio::test]
async fn a_keyframe_burst_passes_and_a_byte_flood_is_closed_with_1008() {
    let s = start(Config::default()).await;
    let limits = &s.relay.config.limits;
    let (rate, burst) = (limits.max_publish_bytes_per_sec as f64, limits.publish_burst_bytes as f64);
    let call = Call::start(s.addr, "r", None).await;
    let mut ws = client::connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut ws).await;
    let t0 = std::time::Instant::now();
    send(&mut ws, &header()).await;
    // A 1 MiB texture keyframe in 32 KiB pieces, all at once: within the burst.
    let total = 1 << 20;
    for offset in (0..total).step_by(32 * 1024) {
        let piece = KeyframeChunk { total, offset, data: vec![0x5a; 32 * 1024] };
        send(&mut ws, &Packet::Keyframe(piece)).await;
    }
    send(&mut ws, &frame(0, true, 24)).await;
    let mut ok = client::connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut ok).await;
    // Still connected after the keyframe: it answers a list.
    ws.send(control_message(&ClientMsg::List)).await.unwrap();
    loop {
        match next(&mut ws).await {
            Event::Control(ServerMsg::Streams { .. }) => break,
            Event::Closed { code, reason } => panic!("keyframe burst was closed: {code:?} {reason}"),
            _ => {}
        }
    }
    // Then 48 KiB frames as fast as it can: at 200 packets/s that is 9.4 MiB/s.
    flood(&mut ws, (1..200).map(|i| Message::binary(frame(i, true, 48 * 1024).encode())), "bytes/s").await;
    assert_eq!(hits(&s, Limit::ByteRate), 1.0);
    let accepted = server::metrics::sample(&s.relay.render_metrics(), "salam_bytes_in_total").unwrap();
    let bound = burst + rate * t0.elapsed().as_secs_f64() + 4096.0;
    assert!(accepted > total as f64 && accepted <= bound, "accepted {accepted} B, bound {bound}");
    call.finish().await;
}

#[tokio::test]
async fn connections_per_address_are_capped_with_http_429() {
    let limits = Limits { max_connections_per_addr: 4, ..Limits::default() };
    let s = start(Config { limits, ..Config::default() }).await;
    let call = Call::start(s.addr, "r", None).await;
    let a = client::connect(&target(s.addr, "r", Role::View)).await.unwrap();
    let _b = client::connect(&target(s.addr, "r", Role::View)).await.unwrap();
    let (status, body) = refused(&target(s.addr, "r", Role::View)).await;
    assert_eq!(status, 429, "{body}");
    assert!(body.contains("from this address"), "{body}");
    assert_eq!(hits(&s, Limit::ConnectionsPerAddr), 1.0);
    // A closed connection gives its place back.
    drop(a);
    let t0 = std::time::Instant::now();
    loop {
        match client::connect(&target(s.addr, "r", Role::View)).await {
            Ok(_) => break,
            Err(_) if t0.elapsed().as_secs() < 10 => {
                tokio::time::sleep(std::time::Duration::from_millis(20)).await
            }
            Err(e) => panic!("place never came back: {e}"),
        }
    }
    call.finish().await;
}

#[tokio::test]
async fn connections_in_total_are_capped_with_http_503() {
    let limits = Limits { max_connections: 3, ..Limits::default() };
    let s = start(Config { limits, ..Config::default() }).await;
    let call = Call::start(s.addr, "r", None).await;
    let _a = client::connect(&target(s.addr, "other", Role::View)).await.unwrap();
    let (status, body) = refused(&target(s.addr, "other", Role::View)).await;
    assert_eq!(status, 503, "{body}");
    assert!(body.contains("relay full"), "{body}");
    assert_eq!(hits(&s, Limit::Connections), 1.0);
    call.finish().await;
}

#[tokio::test]
async fn connections_per_token_are_capped_with_http_429() {
    let limits = Limits { max_connections_per_token: 2, ..Limits::default() };
    let s = start(Config { limits, ..secret_config() }).await;
    let call = Call::start(s.addr, "r", Some(token("r", Role::Publish, 600))).await;
    let mut t = target(s.addr, "r", Role::View);
    t.token = Some(token("r", Role::View, 600));
    let _a = client::connect(&t).await.unwrap();
    let _b = client::connect(&t).await.unwrap();
    let (status, body) = refused(&t).await;
    assert_eq!(status, 429, "{body}");
    assert!(body.contains("with this token"), "{body}");
    assert_eq!(hits(&s, Limit::ConnectionsPerToken), 1.0);
    call.finish().await;
}

#[tokio::test]
async fn tokens_beyond_the_maximum_lifetime_are_refused_with_http_401() {
    let s = start(secret_config()).await;
    let max = s.relay.config.limits.max_token_lifetime.as_secs();
    let call = Call::start(s.addr, "r", Some(token("r", Role::Publish, max))).await;
    let mut t = target(s.addr, "r", Role::View);
    t.token = Some(token("r", Role::View, 30 * 86_400));
    let (status, body) = refused(&t).await;
    assert_eq!(status, 401, "{body}");
    assert!(body.contains("lifetime exceeds"), "{body}");
    assert_eq!(hits(&s, Limit::TokenLifetime), 1.0);
    call.finish().await;
}

#[tokio::test]
async fn bad_messages_close_only_their_sender() {
    let limits = Limits { max_message_bytes: 1024, ..Limits::default() };
    let s = start(Config { limits, ..Config::default() }).await;
    let call = Call::start(s.addr, "r", None).await;
    let attacks: [(&str, Role, Message, u16, &str); 5] = [
        ("oversize", Role::Publish, Message::binary(frame(0, true, 4000).encode()), 1009, "message too big"),
        ("not an envelope", Role::Publish, Message::binary(vec![0xff; 6]), 1007, "malformed packet"),
        (
            "frame before header",
            Role::Publish,
            Message::binary(frame(0, true, 4).encode()),
            1008,
            "before a stream header",
        ),
        ("viewer publishes", Role::View, Message::binary(header().encode()), 1008, "may only view"),
        ("bad control JSON", Role::View, Message::text("{not json"), 1007, "malformed control"),
    ];
    for (what, role, msg, want, text) in attacks {
        let mut ws = client::connect(&target(s.addr, "r", role)).await.unwrap();
        welcome(&mut ws).await;
        let _ = ws.send(msg).await;
        let (code, reason) = closed(&mut ws).await;
        assert_eq!(code, Some(want), "{what}: {reason}");
        assert!(reason.contains(text), "{what}: {reason}");
    }
    assert_eq!(hits(&s, Limit::MessageSize), 1.0);
    call.finish().await;
}
