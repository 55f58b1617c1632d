//! `client::Publisher` against a real relay that goes away mid-stream: the
//! publisher reconnects to the relay that comes back on the same address,
//! re-sends the stream header, skips P-frames until the next I-frame, and a
//! viewer of the new relay gets exactly header, I-frame, what follows, End.

#[path = "../../server/tests/common/mod.rs"]
mod common;

use client::publish::{PublishError, Publisher};
use client::{ClientError, join};
use common::{END, collect_until_end, frame, header, target};
use fap::packet::Packet;
use server::token::Role;
use server::{Config, Relay};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio::sync::{mpsc, oneshot};

/// Serves `relay` on `addr` until `stop` fires.
fn serve_on(
    addr: std::net::SocketAddr,
    relay: Arc<Relay>,
) -> (oneshot::Sender<()>, tokio::task::JoinHandle<()>) {
    let (tx, rx) = oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let l = tokio::net::TcpListener::bind(addr).await.unwrap();
        server::serve(l, relay, async move {
            let _ = rx.await;
        })
        .await
        .unwrap();
    });
    (tx, task)
}

/// Waits until `relay` lists a stream.
async fn until_streaming(relay: &Relay) {
    for _ in 0..200 {
        if relay.stats().iter().any(|r| !r.streams.is_empty()) {
            return;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    panic!("no stream on the relay within 2 s");
}

#[tokio::test]
async fn reconnects_resends_the_header_and_resumes_at_an_i_frame() {
    let first = common::start(Config::default()).await;
    let addr = first.addr;
    let publisher = Publisher::new(target(addr, "r", Role::Publish), 20);
    let keyframe = publisher.keyframe();
    let (tx, rx) = mpsc::channel::<Packet>(16);
    let run = tokio::spawn(async move { publisher.run(rx, |_| {}).await });
    for p in [header(), frame(0, true, 8), frame(1, false, 8)] {
        tx.send(p).await.unwrap();
    }
    until_streaming(&first.relay).await;

    // The relay goes away (1001 to everyone) and another comes up on its address.
    let common::Running { stop, task, .. } = first;
    let _ = stop.unwrap().send(());
    task.await.unwrap().unwrap();
    let second = Arc::new(Relay::new(Config::default()));
    let (stop2, task2) = serve_on(addr, second.clone());
    let (mut viewer, _) = join(&target(addr, "r", Role::View), 20).await.unwrap();
    until_streaming(&second).await;
    assert!(keyframe.load(Ordering::Relaxed), "a reconnect asks the producer for an I-frame");

    for p in [frame(2, false, 8), frame(3, false, 8), frame(4, true, 8), frame(5, false, 8), END] {
        tx.send(p).await.unwrap();
    }
    let got = collect_until_end(&mut viewer).await;
    let want: Vec<Vec<u8>> =
        [header(), frame(4, true, 8), frame(5, false, 8), END].iter().map(Packet::encode).collect();
    assert_eq!(got, want);
    let st = run.await.unwrap().unwrap();
    assert_eq!((st.reconnects, st.skipped, st.packets), (1, 2, 6));
    let _ = stop2.send(());
    task2.await.unwrap();
}

#[tokio::test]
async fn a_policy_close_is_fatal_not_retried() {
    let relay = common::start(Config::default()).await;
    let publisher = Publisher::new(target(relay.addr, "r", Role::Publish), 20);
    let (tx, rx) = mpsc::channel::<Packet>(16);
    let run = tokio::spawn(async move { publisher.run(rx, |_| {}).await });
    // A frame before any header is against the rules: the relay closes with 1008.
    tx.send(frame(0, true, 8)).await.unwrap();
    match tokio::time::timeout(Duration::from_secs(10), run).await.unwrap().unwrap() {
        Err(PublishError::Client(ClientError::Closed { code: Some(1008), .. })) => {}
        other => panic!("expected a 1008 close, got {:?}", other.map(|s| s.reconnects)),
    }
}
