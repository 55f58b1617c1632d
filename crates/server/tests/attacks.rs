//! Attacks and faults against a real relay on a loopback port, one test each:
//! what the attacker sends, what the relay answers (HTTP status or close code),
//! and that a call in the same room ([`common::Call`]) loses nothing. The table
//! in `proto/CONTROL.md` ("Attacks and faults") is built from these tests.

mod common;

use common::*;
use futures_util::SinkExt;
use server::Config;
use server::token::{Claims, Role, mint, unix_now};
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
    let mut victim = server::client::connect(&target(s.addr, "r", Role::View)).await.unwrap();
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
    let mut late = server::client::connect(&target(s.addr, "r", Role::View)).await.unwrap();
    welcome(&mut late).await;
    call.finish().await;
}
