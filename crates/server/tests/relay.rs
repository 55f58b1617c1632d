//! End-to-end relay tests over real loopback sockets (127.0.0.1:0 only).

mod common;

use client::{ClientError, Event, WsStream, connect};
use common::*;
use fap::packet::Packet;
use futures_util::SinkExt;
use server::control::{ClientMsg, ServerMsg};
use server::token::{Claims, Role, mint, unix_now};
use server::{Config, Limits};
use std::net::SocketAddr;
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;

#[tokio::test]
async fn two_viewers_get_bit_identical_packets() {
    let s = start(Config::default()).await;
    let mut v1 = connect(&target(s.addr, "call", Role::View)).await.unwrap();
    let mut v2 = connect(&target(s.addr, "call", Role::View)).await.unwrap();
    welcome(&mut v1).await;
    welcome(&mut v2).await;
    let mut p = connect(&target(s.addr, "call", Role::Publish)).await.unwrap();
    let pid = welcome(&mut p).await;
    let mut sent = vec![header()];
    sent.extend((0..60).map(|i| frame(i, i.is_multiple_of(15), 30)));
    sent.push(END);
    for pk in &sent {
        send(&mut p, pk).await;
    }
    let want: Vec<Vec<u8>> = sent.iter().map(Packet::encode).collect();
    assert_eq!(collect_until_end(&mut v1).await, want);
    assert_eq!(collect_until_end(&mut v2).await, want);
    let rooms: serde_json::Value = serde_json::to_value(s.relay.stats()).unwrap();
    assert_eq!(rooms[0]["participants"].as_array().unwrap().len(), 3, "{rooms}");
    let metrics = s.relay.render_metrics();
    assert_eq!(server::metrics::sample(&metrics, "salam_packets_in_total"), Some(want.len() as f64));
    assert_eq!(server::metrics::sample(&metrics, "salam_drops_total"), Some(0.0));
    assert!(pid > 0);
}

#[tokio::test]
async fn late_joiner_starts_at_last_intra_and_converges() {
    let s = start(Config::default()).await;
    let mut early = connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut early).await;
    let mut p = connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut p).await;
    send(&mut p, &header()).await;
    for i in 0..25 {
        send(&mut p, &frame(i, i.is_multiple_of(10), 20)).await;
    }
    // The early viewer has everything once it has frame 24: the relay then holds 20..=24.
    loop {
        if let Event::Packet { packet: Packet::Frame(f), .. } = next(&mut early).await
            && f.seq == 24
        {
            break;
        }
    }
    let mut late = connect(&target(s.addr, "r", Role::View)).await.unwrap();
    match next(&mut late).await {
        Event::Control(ServerMsg::Welcome { streams, .. }) => assert_eq!(streams.len(), 1),
        e => panic!("{e:?}"),
    }
    assert_eq!(next(&mut late).await, Event::Packet { stream: 2, packet: header(), raw: header().encode() });
    for i in 20..25 {
        match next(&mut late).await {
            Event::Packet { packet: Packet::Frame(f), .. } => {
                assert_eq!(u32::from(f.seq), i);
                assert_eq!(f.is_intra(), i == 20, "replay starts at the last I-frame");
            }
            e => panic!("{e:?}"),
        }
    }
    for i in 25..32 {
        send(&mut p, &frame(i, i.is_multiple_of(10), 20)).await;
    }
    send(&mut p, &END).await;
    let a = collect_until_end(&mut early).await;
    let b = collect_until_end(&mut late).await;
    assert_eq!(a, b, "after the replay both viewers see the same packets");
}

#[tokio::test]
async fn stalled_viewer_does_not_delay_others_and_its_queue_stays_bounded() {
    let limits = Limits {
        viewer_queue: 16,
        max_packets_per_sec: 1_000_000,
        max_publish_bytes_per_sec: u32::MAX,
        publish_burst_bytes: u32::MAX,
        ..Limits::default()
    };
    let s = start(Config { limits, secret: None, ..Config::default() }).await;
    let mut stalled = connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut stalled).await;
    let mut fast = connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut fast).await;
    let mut p = connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut p).await;
    let n = 1500u32;
    // The reading viewer reports progress; the publisher keeps at most 8 packets ahead of
    // it, so it never lags, while the stalled one (never read) fills its socket and queue.
    let (seen_tx, mut seen) = tokio::sync::watch::channel(0u32);
    let reader = tokio::spawn(async move {
        let mut got = Vec::new();
        loop {
            match next(&mut fast).await {
                Event::Packet { packet: Packet::End { .. }, raw, .. } => {
                    got.push(raw);
                    break;
                }
                Event::Packet { raw, .. } => {
                    got.push(raw);
                    seen_tx.send_replace(got.len() as u32);
                }
                Event::Closed { code, reason } => panic!("fast viewer closed: {code:?} {reason}"),
                Event::Control(_) => {}
            }
        }
        (got, fast)
    });
    send(&mut p, &header()).await;
    let mut max_queued = 0;
    for i in 0..n {
        seen.wait_for(|&k| k + 8 > i).await.unwrap();
        // 16 KiB packets fill the stalled viewer's socket buffers quickly.
        send(&mut p, &frame(i, i.is_multiple_of(50), 16 * 1024)).await;
        if i.is_multiple_of(100) {
            let st = s.relay.stats();
            for part in &st[0].participants {
                max_queued = max_queued.max(part.queued);
            }
        }
    }
    send(&mut p, &END).await;
    let (got, _fast) = reader.await.unwrap();
    assert_eq!(got.len() as u32, n + 2, "the reading viewer lost nothing");
    assert!(max_queued <= 16, "queue bounded: saw {max_queued}");
    let m = s.relay.render_metrics();
    let drops = server::metrics::sample(&m, "salam_drops_total").unwrap();
    assert!(drops > 0.0, "the stalled viewer must have lost packets\n{m}");
    assert!(server::metrics::sample(&m, "salam_keyframe_requests_total").unwrap() >= 1.0);
    drop(stalled);
}

#[tokio::test]
async fn tokens_are_checked() {
    let secret = b"test-secret".to_vec();
    let s =
        start(Config { limits: Limits::default(), secret: Some(secret.clone()), ..Config::default() }).await;
    let tok = |room: &str, role, exp| mint(&secret, &Claims { room: room.into(), role, exp }).unwrap();
    let mut t = target(s.addr, "r", Role::View);
    t.role = None;
    let refused = |r: Result<WsStream, ClientError>| match r {
        Err(ClientError::Refused { status, body }) => (status, body),
        other => panic!("expected refusal, got {:?}", other.map(|_| ())),
    };
    assert_eq!(refused(connect(&t).await).0, 401);
    t.token = Some(tok("other", Role::Publish, unix_now() + 60));
    let (st, body) = refused(connect(&t).await);
    assert_eq!(st, 401);
    assert!(body.contains("other"), "{body}");
    t.token = Some(tok("r", Role::Publish, unix_now() - 1));
    assert!(refused(connect(&t).await).1.contains("expired"));
    t.token = Some(
        mint(b"wrong", &Claims { room: "r".into(), role: Role::Publish, exp: unix_now() + 60 }).unwrap(),
    );
    assert!(refused(connect(&t).await).1.contains("signature"));
    t.token = Some(tok("r", Role::View, unix_now() + 60));
    t.role = Some(Role::Publish);
    assert_eq!(refused(connect(&t).await).0, 403);
    t.role = None;
    let mut v = connect(&t).await.unwrap();
    match next(&mut v).await {
        Event::Control(ServerMsg::Welcome { role, .. }) => assert_eq!(role, Role::View),
        e => panic!("{e:?}"),
    }
    // A viewer that tries to publish anyway is closed with a policy violation.
    send(&mut v, &header()).await;
    let (code, reason) = closed(&mut v).await;
    assert_eq!(code, Some(1008), "{reason}");
    t.token = Some(tok("r", Role::Publish, unix_now() + 60));
    let mut p = connect(&t).await.unwrap();
    match next(&mut p).await {
        Event::Control(ServerMsg::Welcome { role, .. }) => assert_eq!(role, Role::Publish),
        e => panic!("{e:?}"),
    }
}

#[tokio::test]
async fn malformed_packet_closes_only_its_sender() {
    let s = start(Config::default()).await;
    let mut v = connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut v).await;
    let mut good = connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut good).await;
    let mut bad = connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut bad).await;
    bad.send(Message::binary(vec![0xff, 0xff, 0xff, 0xff, 0xff, 0x13])).await.unwrap();
    let (code, reason) = closed(&mut bad).await;
    assert_eq!(code, Some(1007));
    assert!(reason.contains("malformed packet"), "{reason}");
    let mut bad2 = connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut bad2).await;
    send(&mut bad2, &frame(0, true, 4)).await;
    let (code, reason) = closed(&mut bad2).await;
    assert_eq!(code, Some(1008));
    assert!(reason.contains("before a stream header"), "{reason}");
    let mut bad3 = connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut bad3).await;
    bad3.send(Message::text("{not json")).await.unwrap();
    assert_eq!(closed(&mut bad3).await.0, Some(1007));
    // The rest of the room carries on.
    send(&mut good, &header()).await;
    send(&mut good, &frame(0, true, 4)).await;
    send(&mut good, &END).await;
    assert_eq!(collect_until_end(&mut v).await.len(), 3);
    good.send(client::control_message(&ClientMsg::List)).await.unwrap();
    loop {
        match next(&mut good).await {
            Event::Control(ServerMsg::Streams { .. }) => break,
            Event::Closed { .. } => panic!("good publisher was closed"),
            _ => {}
        }
    }
}

#[tokio::test]
async fn limits_close_with_codes_and_reasons() {
    let limits = Limits {
        max_message_bytes: 1024,
        max_packets_per_sec: 20,
        max_participants_per_room: 2,
        max_rooms: 2,
        ..Limits::default()
    };
    let s = start(Config { limits, secret: None, ..Config::default() }).await;
    let mut big = connect(&target(s.addr, "a", Role::Publish)).await.unwrap();
    welcome(&mut big).await;
    let _ = big.send(Message::binary(frame(0, true, 4000).encode())).await;
    let (code, reason) = closed(&mut big).await;
    assert_eq!(code, Some(1009), "{reason}");
    let mut fast = connect(&target(s.addr, "a", Role::Publish)).await.unwrap();
    welcome(&mut fast).await;
    send(&mut fast, &header()).await;
    for i in 0..40 {
        if fast.send(Message::binary(frame(i, true, 4).encode())).await.is_err() {
            break;
        }
    }
    let (code, reason) = closed(&mut fast).await;
    assert_eq!(code, Some(1008));
    assert!(reason.contains("rate limit"), "{reason}");
    let _a1 = connect(&target(s.addr, "a", Role::View)).await.unwrap();
    let mut a2 = connect(&target(s.addr, "a", Role::View)).await.unwrap();
    welcome(&mut a2).await;
    let mut a3 = connect(&target(s.addr, "a", Role::View)).await.unwrap();
    let (code, reason) = closed(&mut a3).await;
    assert_eq!(code, Some(1013));
    assert!(reason.contains("room full"), "{reason}");
    let mut b = connect(&target(s.addr, "b", Role::View)).await.unwrap();
    welcome(&mut b).await;
    let mut c = connect(&target(s.addr, "c", Role::View)).await.unwrap();
    let (code, reason) = closed(&mut c).await;
    assert_eq!(code, Some(1013));
    assert!(reason.contains("server full"), "{reason}");
}

#[tokio::test]
async fn shutdown_sends_close_frames_and_returns() {
    let mut s = start(Config::default()).await;
    let mut v = connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut v).await;
    let mut p = connect(&target(s.addr, "r", Role::Publish)).await.unwrap();
    welcome(&mut p).await;
    s.stop.take().unwrap().send(()).unwrap();
    let (code, reason) = closed(&mut v).await;
    assert_eq!((code, reason.as_str()), (Some(1001), "server shutting down"));
    assert_eq!(closed(&mut p).await.0, Some(1001));
    tokio::time::timeout(Duration::from_secs(10), s.task).await.unwrap().unwrap().unwrap();
}

#[tokio::test(start_paused = true)]
async fn idle_connections_time_out_in_virtual_time() {
    let s = start(Config::default()).await;
    let idle = Limits::default().idle_timeout;
    // An active client (a message every 10 s) is kept for a minute and beyond.
    let mut active = connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut active).await;
    let mut silent = connect(&target(s.addr, "r", Role::View)).await.unwrap();
    let t0 = tokio::time::Instant::now();
    for _ in 0..3 {
        tokio::time::sleep(Duration::from_secs(10)).await;
        active.send(client::control_message(&ClientMsg::List)).await.unwrap();
    }
    tokio::time::sleep(Duration::from_secs(1)).await;
    // The silent one never read (so never answered a ping) and is closed at the timeout.
    let (code, reason) = closed(&mut silent).await;
    assert_eq!(code, Some(1001), "{reason}");
    assert!(reason.contains("idle timeout"), "{reason}");
    assert!(t0.elapsed() >= idle);
    for _ in 0..3 {
        tokio::time::sleep(Duration::from_secs(10)).await;
        active.send(client::control_message(&ClientMsg::List)).await.unwrap();
    }
    // The active one is still there: it answers the list.
    loop {
        match next(&mut active).await {
            Event::Control(ServerMsg::Streams { .. }) => break,
            Event::Closed { code, reason } => panic!("active client closed: {code:?} {reason}"),
            _ => {}
        }
    }
}

/// Upgrades with raw headers (what a browser sends), returning the HTTP status
/// and the subprotocol the relay chose.
async fn upgrade(addr: SocketAddr, path: &str, extra: &[(&'static str, &str)]) -> (u16, Option<String>) {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let mut req = format!("ws://{addr}{path}").into_client_request().unwrap();
    for (k, v) in extra {
        req.headers_mut().insert(*k, v.parse().unwrap());
    }
    match tokio_tungstenite::connect_async(req).await {
        Ok((_, resp)) => (
            resp.status().as_u16(),
            resp.headers().get("sec-websocket-protocol").map(|v| v.to_str().unwrap().to_string()),
        ),
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => (resp.status().as_u16(), None),
        Err(e) => panic!("{e}"),
    }
}

#[tokio::test]
async fn origin_is_checked_and_a_token_may_come_as_a_subprotocol() {
    let secret = b"origin-secret".to_vec();
    let config = Config {
        limits: Limits::default(),
        secret: Some(secret.clone()),
        allowed_origins: vec!["https://app.example".into()],
        ..Config::default()
    };
    let s = start(config).await;
    let tok = mint(&secret, &Claims { room: "r".into(), role: Role::View, exp: unix_now() + 60 }).unwrap();
    let proto = format!("salam, token.{tok}");
    let path = "/ws/r?role=view";
    let own = format!("http://{}", s.addr);
    // The relay's own pages, an allowed origin, and native clients (no Origin) get in.
    assert_eq!(
        upgrade(s.addr, path, &[("origin", &own), ("sec-websocket-protocol", &proto)]).await,
        (101, Some("salam".into()))
    );
    let allowed = [("origin", "https://app.example"), ("sec-websocket-protocol", proto.as_str())];
    assert_eq!(upgrade(s.addr, path, &allowed).await.0, 101);
    assert_eq!(upgrade(s.addr, path, &[("sec-websocket-protocol", &proto)]).await.0, 101);
    // A foreign page is refused before its token is even looked at.
    let foreign = [("origin", "http://evil.example"), ("sec-websocket-protocol", proto.as_str())];
    assert_eq!(upgrade(s.addr, path, &foreign).await.0, 403);
    // Without the token subprotocol a secret relay still wants a token.
    assert_eq!(upgrade(s.addr, path, &[("origin", &own), ("sec-websocket-protocol", "salam")]).await.0, 401);
    // The pages themselves are served.
    assert_eq!(s.relay.config.allowed_origins.len(), 1);
    assert!(server::web::page_bytes() > 10_000);
}
