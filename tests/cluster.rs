//! Rooms across relay nodes: a real Debian `nats-server` on a free loopback
//! port and two real `salam serve --nats` processes, driven by websocket
//! clients. Skips (with the reason) when `nats-server` is not installed, and
//! fails instead when `CI` is set: `.ci/run` installs it.

use fap::packet::{FramePacket, Packet, Start};

/// The end-of-stream packet (envelope 2 carries the next packet number; the relay does not read it).
const END: Packet = Packet::End { seq: 0, frames: 0 };
use client::loadgen::http_get;
use client::{Event, Target, WsStream, connect, next_event};
use futures_util::{SinkExt, StreamExt};
use server::control::ServerMsg;
use server::token::Role;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const SALAM: &str = env!("CARGO_BIN_EXE_salam");

/// The real packets of the bundled sample stream.
const SAMPLE: &[u8] = include_bytes!("../proto/vectors/sample_default.salam");

mod common;
use common::Proc;

/// The nats-server binary, or `None` (printed) when the test must skip.
fn nats_or_skip(test: &str) -> Option<PathBuf> {
    let found = client::loadgen::nats_server_binary();
    if found.is_none() {
        assert!(std::env::var_os("CI").is_none(), "{test}: nats-server not installed, and CI is set");
        eprintln!("{test}: SKIPPED: nats-server not installed (apt-get install nats-server)");
    }
    found
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn start_nats(bin: &Path, port: u16) -> Proc {
    Proc(client::loadgen::spawn_nats_server(bin, port).unwrap())
}

/// A relay node on its own loopback port, joined to NATS at `port`.
fn start_node(nats_port: u16) -> (Proc, String) {
    let mut child = Command::new(SALAM)
        .args(["serve", "--addr", "127.0.0.1:0", "--nats", &format!("nats://127.0.0.1:{nats_port}")])
        .env_remove("SALAM_SECRET")
        .env("SALAM_LOG", "error")
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let addr = line.trim().strip_prefix("listening on http://").expect("listening line").to_string();
    (Proc(child), addr)
}

/// nats-server and two relay nodes on it, each connected.
struct Cluster {
    port: u16,
    nats: Option<Proc>,
    node_a: Proc,
    _node_b: Proc,
    a: String,
    b: String,
}

impl Cluster {
    async fn start(bin: &Path) -> Self {
        let port = free_port();
        let nats = Some(start_nats(bin, port));
        let (node_a, a) = start_node(port);
        let (node_b, b) = start_node(port);
        wait_health(&a, "nats: connected", Duration::from_secs(10)).await;
        wait_health(&b, "nats: connected", Duration::from_secs(10)).await;
        Self { port, nats, node_a, _node_b: node_b, a, b }
    }
}

/// Waits until `/healthz` of `addr` contains `want`.
async fn wait_health(addr: &str, want: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let h = http_get(addr, "/healthz").await.unwrap_or_default();
        if h.contains(want) {
            return h;
        }
        assert!(t0.elapsed() < limit, "{addr} /healthz never said {want:?}; last: {h:?}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn metric(addr: &str, name: &str) -> f64 {
    let m = http_get(addr, "/metrics").await.unwrap();
    server::metrics::sample(&m, name).unwrap_or_else(|| panic!("no {name} in {m}"))
}

async fn join(addr: &str, room: &str, role: Role) -> WsStream {
    let t = Target {
        server: format!("ws://{addr}"),
        room: room.into(),
        token: None,
        role: Some(role),
        name: None,
        ca: None,
    };
    let mut ws = connect(&t).await.unwrap();
    match next(&mut ws).await {
        Event::Control(ServerMsg::Welcome { .. }) => ws,
        e => panic!("expected welcome, got {e:?}"),
    }
}

/// Next meaningful event within 20 s, skipping pings.
async fn next(ws: &mut WsStream) -> Event {
    next_within(ws, Duration::from_secs(20)).await.expect("no event within 20 s")
}

async fn next_within(ws: &mut WsStream, limit: Duration) -> Option<Event> {
    next_event(ws, limit).await.unwrap()
}

/// Raw packets until the stream's End.
async fn collect_until_end(ws: &mut WsStream) -> Vec<Vec<u8>> {
    let mut out = Vec::new();
    loop {
        match next(ws).await {
            Event::Packet { packet: Packet::End { .. }, raw, .. } => {
                out.push(raw);
                return out;
            }
            Event::Packet { raw, .. } => out.push(raw),
            Event::Closed { code, reason } => panic!("closed early: {code:?} {reason}"),
            Event::Control(_) => {}
        }
    }
}

/// The sample stream's header and frames, ending with End.
fn sample_packets() -> Vec<Packet> {
    let mut p: Vec<Packet> = fap::container::read(SAMPLE)
        .unwrap()
        .into_iter()
        .filter(|p| !matches!(p, Packet::End { .. }))
        .collect();
    p.truncate(150);
    p.push(END);
    p
}

async fn send(ws: &mut WsStream, p: &Packet) {
    ws.send(Message::binary(p.encode())).await.unwrap();
}

/// Frame `n` of a test stream; the payload carries `n` itself (the
/// envelope's packet number is only 5 bits), see [`number`].
fn frame(n: u32, intra: bool) -> Packet {
    let mut payload = n.to_le_bytes().to_vec();
    payload.resize(12, n as u8);
    Packet::Frame(FramePacket {
        seq: (n % 32) as u8,
        start: if intra { Start::Intra(n) } else { Start::After(0) },
        face_lost: false,
        count: 1,
        payload,
    })
}

/// The running number [`frame`] put in a frame packet's payload.
fn number(f: &FramePacket) -> u32 {
    f.payload.get(..4).and_then(|b| b.try_into().ok()).map(u32::from_le_bytes).unwrap_or(u32::MAX)
}

/// A publisher sending the sample header, then a frame every 20 ms (an I-frame
/// every 25) until `stop`; answers nothing (the relay's keyframe requests are
/// served by the regular I-frames).
fn stream_forever(mut ws: WsStream, stop: Arc<AtomicBool>) -> tokio::task::JoinHandle<WsStream> {
    tokio::spawn(async move {
        send(&mut ws, &sample_packets()[0]).await;
        let mut seq = 0;
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        while !stop.load(Relaxed) {
            tick.tick().await;
            if ws.send(Message::binary(frame(seq, seq % 25 == 0).encode())).await.is_err() {
                break;
            }
            // Keep the socket read so pings are answered.
            while let Ok(Some(_)) = tokio::time::timeout(Duration::ZERO, ws.next()).await {}
            seq += 1;
        }
        ws
    })
}

/// Frame seqs received within `limit` (stream lifecycle messages are recorded as None).
async fn frames_for(ws: &mut WsStream, limit: Duration) -> Vec<Option<u32>> {
    let deadline = tokio::time::Instant::now() + limit;
    let mut out = Vec::new();
    while let Some(e) = next_within(ws, deadline.saturating_duration_since(tokio::time::Instant::now())).await
    {
        match e {
            Event::Packet { packet: Packet::Frame(f), .. } => out.push(Some(number(&f))),
            Event::Control(ServerMsg::StreamEnded { .. }) => out.push(None),
            Event::Closed { code, reason } => panic!("closed: {code:?} {reason}"),
            _ => {}
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cross_node_delivery_is_bit_identical_to_one_node() {
    let Some(bin) = nats_or_skip("cross_node_delivery_is_bit_identical_to_one_node") else { return };
    let c = Cluster::start(&bin).await;
    let (a, b) = (c.a.clone(), c.b.clone());
    let mut va = join(&a, "call.1", Role::View).await;
    let mut vb = join(&b, "call.1", Role::View).await;
    let mut p = join(&a, "call.1", Role::Publish).await;
    // B subscribes to the room asynchronously after its viewer joined.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let sent = sample_packets();
    for pk in &sent {
        send(&mut p, pk).await;
        tokio::time::sleep(Duration::from_millis(8)).await;
    }
    let want: Vec<Vec<u8>> = sent.iter().map(Packet::encode).collect();
    assert_eq!(collect_until_end(&mut va).await, want, "viewer on the publisher's node");
    assert_eq!(collect_until_end(&mut vb).await, want, "viewer on the other node");
    assert_eq!(metric(&b, "salam_drops_total").await, 0.0);
    assert!(metric(&b, "salam_nats_received_total").await >= want.len() as f64);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn late_join_across_nodes_replays_from_the_last_intra() {
    let Some(bin) = nats_or_skip("late_join_across_nodes_replays_from_the_last_intra") else { return };
    let c = Cluster::start(&bin).await;
    let (a, b) = (c.a.clone(), c.b.clone());
    let mut p = join(&a, "late", Role::Publish).await;
    let header = sample_packets()[0].clone();
    send(&mut p, &header).await;
    for i in 0..12 {
        send(&mut p, &frame(i, i == 0 || i == 7)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Nobody on B until now: B has never seen the stream.
    let mut vb = join(&b, "late", Role::View).await;
    let mut va = join(&a, "late", Role::View).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    // The first packet B hears of the stream makes it fetch the state from A.
    send(&mut p, &frame(12, false)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    send(&mut p, &END).await;
    let mut want = vec![header.encode()];
    want.extend((7..13).map(|i| frame(i, i == 7).encode()));
    want.push(END.encode());
    assert_eq!(collect_until_end(&mut va).await, want, "late joiner on the publisher's node");
    assert_eq!(collect_until_end(&mut vb).await, want, "late joiner on the other node: same packets");
    assert_eq!(metric(&b, "salam_nats_syncs_total").await, 1.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_killed_mid_call_ends_its_streams_elsewhere() {
    let Some(bin) = nats_or_skip("a_node_killed_mid_call_ends_its_streams_elsewhere") else { return };
    let mut c = Cluster::start(&bin).await;
    let (a, b) = (c.a.clone(), c.b.clone());
    let mut vb = join(&b, "kill", Role::View).await;
    // A call local to B as well: it must not notice A's death.
    let mut vb_local = join(&b, "kill", Role::View).await;
    let stop = Arc::new(AtomicBool::new(false));
    let pa = stream_forever(join(&a, "kill", Role::Publish).await, stop.clone());
    let pb = stream_forever(join(&b, "kill", Role::Publish).await, stop.clone());
    let before = frames_for(&mut vb, Duration::from_secs(1)).await;
    assert!(before.iter().flatten().count() > 40, "both streams reach B: {before:?}");
    c.node_a.0.kill().unwrap();
    c.node_a.0.wait().unwrap();
    let t0 = Instant::now();
    let mut ended = None;
    let mut left = false;
    while t0.elapsed() < Duration::from_secs(10) && !(ended.is_some() && left) {
        match next(&mut vb).await {
            Event::Control(ServerMsg::StreamEnded { stream }) => ended = Some(stream),
            Event::Control(ServerMsg::Left { .. }) => left = true,
            Event::Closed { code, reason } => panic!("viewer on B closed: {code:?} {reason}"),
            _ => {}
        }
    }
    let took = t0.elapsed();
    assert!(ended.is_some() && left, "stream of the killed node never ended on B");
    assert!(took < Duration::from_secs(6), "took {took:?}");
    // B's own publisher still reaches B's viewers.
    let after = frames_for(&mut vb_local, Duration::from_secs(1)).await;
    assert!(after.iter().flatten().count() > 20, "local stream on B after A died: {after:?}");
    assert_eq!(metric(&b, "salam_nats_node_timeouts_total").await, 1.0);
    stop.store(true, Relaxed);
    let _ = (pa.await, pb.await);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn nats_restarted_mid_call_local_calls_carry_on_and_rooms_rejoin() {
    let Some(bin) = nats_or_skip("nats_restarted_mid_call_local_calls_carry_on_and_rooms_rejoin") else {
        return;
    };
    let mut c = Cluster::start(&bin).await;
    let (a, b) = (c.a.clone(), c.b.clone());
    let mut va = join(&a, "blip", Role::View).await;
    let mut vb = join(&b, "blip", Role::View).await;
    let stop = Arc::new(AtomicBool::new(false));
    let pa = stream_forever(join(&a, "blip", Role::Publish).await, stop.clone());
    let before = frames_for(&mut vb, Duration::from_secs(1)).await;
    assert!(before.iter().flatten().count() > 20, "remote viewer before the outage: {before:?}");

    c.nats = None;
    wait_health(&a, "nats: disconnected", Duration::from_secs(10)).await;
    assert_eq!(metric(&a, "salam_nats_connected").await, 0.0);
    assert!(metric(&a, "salam_nats_disconnects_total").await >= 1.0);
    // The local viewer keeps its call through the outage, without a gap.
    let during = frames_for(&mut va, Duration::from_secs(2)).await;
    let seqs: Vec<u32> = during.iter().flatten().copied().collect();
    assert!(seqs.len() > 60, "local frames during the outage: {during:?}");
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "local stream had a gap: {seqs:?}");
    assert!(!during.contains(&None), "local stream ended: {during:?}");
    // The remote viewer is told the stream ended rather than left hanging.
    let cut = frames_for(&mut vb, Duration::from_secs(5)).await;
    assert!(cut.contains(&None), "B never ended the unreachable stream: {cut:?}");

    c.nats = Some(start_nats(&bin, c.port));
    wait_health(&a, "nats: connected", Duration::from_secs(15)).await;
    wait_health(&b, "nats: connected", Duration::from_secs(15)).await;
    // Back: B fetches the stream's state again and the viewer there gets it from an I-frame.
    let t0 = Instant::now();
    let mut got = Vec::new();
    while t0.elapsed() < Duration::from_secs(10) && got.len() < 20 {
        match next(&mut vb).await {
            Event::Packet { packet: Packet::Header(_), .. } => got.clear(),
            Event::Packet { packet: Packet::Frame(f), .. } => {
                if got.is_empty() {
                    assert!(matches!(f.start, Start::Intra(_)), "first frame after rejoin is not an I-frame");
                }
                got.push(number(&f));
            }
            Event::Closed { code, reason } => panic!("viewer on B closed: {code:?} {reason}"),
            _ => {}
        }
    }
    assert!(got.len() >= 20, "stream did not come back to B: {got:?}");
    assert!(got.windows(2).all(|w| w[1] == w[0] + 1), "gap after rejoin: {got:?}");
    stop.store(true, Relaxed);
    let _ = pa.await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keyframe_requests_reach_the_publisher_on_its_node() {
    let Some(bin) = nats_or_skip("keyframe_requests_reach_the_publisher_on_its_node") else { return };
    let c = Cluster::start(&bin).await;
    let mut vb = join(&c.b, "kf", Role::View).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let mut p = join(&c.a, "kf", Role::Publish).await;
    send(&mut p, &sample_packets()[0]).await;
    send(&mut p, &frame(0, true)).await;
    // The stream id the viewer on B knows the publisher by (B's own numbering).
    let shown = loop {
        if let Event::Control(ServerMsg::StreamStarted(info)) = next(&mut vb).await {
            break info.id;
        }
    };
    vb.send(client::control_message(&server::control::ClientMsg::KeyframeRequest { stream: shown }))
        .await
        .unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    loop {
        let left = deadline.saturating_duration_since(tokio::time::Instant::now());
        match next_within(&mut p, left).await {
            Some(Event::Control(ServerMsg::KeyframeRequest { .. })) => break,
            Some(_) => {}
            None => panic!("no keyframe_request reached the publisher within 5 s"),
        }
    }
    assert!(metric(&c.a, "salam_keyframe_requests_total").await >= 1.0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_shut_down_ends_its_streams_elsewhere_at_once() {
    let Some(bin) = nats_or_skip("a_node_shut_down_ends_its_streams_elsewhere_at_once") else { return };
    let c = Cluster::start(&bin).await;
    let mut vb = join(&c.b, "bye", Role::View).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let stop = Arc::new(AtomicBool::new(false));
    let pa = stream_forever(join(&c.a, "bye", Role::Publish).await, stop.clone());
    let before = frames_for(&mut vb, Duration::from_millis(500)).await;
    assert!(before.iter().flatten().count() > 10, "stream reaches B: {before:?}");
    let t0 = Instant::now();
    // SIGTERM: the node closes its sockets and tells the bus before it exits.
    assert!(Command::new("kill").args(["-TERM", &c.node_a.0.id().to_string()]).status().unwrap().success());
    loop {
        match next(&mut vb).await {
            Event::Control(ServerMsg::Left { .. }) => break,
            Event::Closed { code, reason } => panic!("viewer on B closed: {code:?} {reason}"),
            _ => {}
        }
    }
    let took = t0.elapsed();
    assert!(took < Duration::from_secs(2), "took {took:?}: the heartbeat timeout, not the departure");
    assert_eq!(metric(&c.b, "salam_nats_node_timeouts_total").await, 0.0);
    stop.store(true, Relaxed);
    let _ = pa.await;
}
