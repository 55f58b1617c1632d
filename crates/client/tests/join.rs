//! `client::join` against a real relay on a loopback port: it waits out a
//! relay that is not up yet (backoff), stops at once on a refusal, and gives
//! up after its attempts with one line naming the relay.

use client::{ClientError, Target, join};
use server::control::ServerMsg;
use server::token::Role;
use server::{Config, Relay};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn target(addr: std::net::SocketAddr) -> Target {
    Target {
        server: format!("ws://{addr}"),
        room: "r".into(),
        token: None,
        role: Some(Role::View),
        name: None,
        ca: None,
    }
}

/// A free loopback port (bound, then released).
fn free_addr() -> std::net::SocketAddr {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap()
}

#[tokio::test]
async fn join_waits_for_a_relay_that_comes_up_late() {
    let addr = free_addr();
    let relay = Arc::new(Relay::new(Config::default()));
    let r = relay.clone();
    // The relay comes up after the first two attempts (0 ms, +200 ms) have failed.
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(450)).await;
        let l = tokio::net::TcpListener::bind(addr).await.unwrap();
        server::serve(l, r, std::future::pending()).await.unwrap();
    });
    let t0 = Instant::now();
    let (_ws, welcome) = join(&target(addr), 8).await.unwrap();
    assert!(matches!(welcome, ServerMsg::Welcome { .. }), "{welcome:?}");
    assert!(t0.elapsed() >= Duration::from_millis(450));
    assert_eq!(relay.stats()[0].participants.len(), 1);
}

#[tokio::test]
async fn join_gives_up_after_its_attempts_in_one_line() {
    let addr = free_addr();
    let e = join(&target(addr), 3).await.unwrap_err();
    assert!(matches!(e, ClientError::GaveUp { attempts: 3, .. }), "{e}");
    let text = e.to_string();
    assert!(
        text.contains(&addr.to_string()) && text.contains("3 attempts") && !text.contains('\n'),
        "{text}"
    );
}

#[tokio::test]
async fn join_stops_at_once_on_a_refusal() {
    let relay = Arc::new(Relay::new(Config { secret: Some(b"k".to_vec()), ..Config::default() }));
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    tokio::spawn(server::serve(l, relay, std::future::pending()));
    let t0 = Instant::now();
    match join(&target(addr), 8).await {
        Err(ClientError::Refused { status: 401, .. }) => {}
        other => panic!("expected a 401 refusal, got {:?}", other.map(|_| ())),
    }
    assert!(t0.elapsed() < Duration::from_millis(200), "no backoff after a refusal");
}
