//! The load generator behind `salam bench relay`: simulated publishers and
//! viewers on loopback against a running relay, measuring delivered packets,
//! sender → viewer latency, losses and the relay's memory.

use crate::{ClientError, Target, WsStream, connect};
use fap::packet::{FramePacket, Packet, Start, StreamHeader};
use futures_util::{SinkExt, StreamExt};
use relay_proto::Role;
use relay_proto::control::split_packet;
use std::sync::Arc;
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering::Relaxed};
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::task::JoinSet;
use tokio_tungstenite::tungstenite::Message;

/// Latency histogram resolution and range: 10 µs buckets up to 2 s.
const BUCKET_US: u64 = 10;
const BUCKETS: usize = 200_000;

/// What to simulate.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Rooms.
    pub rooms: usize,
    /// Pure viewers per room.
    pub viewers: usize,
    /// Publishers per room (2 = a two-party call: each also views the other).
    pub publishers: usize,
    /// Seconds of traffic.
    pub seconds: f64,
    /// Packets per second per publisher.
    pub rate: f64,
    /// Payload bytes per packet (real FAP packets are ~20 bytes).
    pub payload: usize,
    /// An I-frame every this many packets.
    pub keyint: u32,
    /// Idle viewers to connect first, to measure relay memory per idle viewer.
    pub idle: usize,
    /// Connections opened at once while ramping up.
    pub concurrency: usize,
}

impl Default for BenchOptions {
    fn default() -> Self {
        Self {
            rooms: 1,
            viewers: 100,
            publishers: 1,
            seconds: 10.0,
            rate: 30.0,
            payload: 16,
            keyint: 50,
            idle: 0,
            concurrency: 64,
        }
    }
}

/// What was measured.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct BenchReport {
    /// Packets published (all publishers).
    pub sent: u64,
    /// Packet deliveries expected (sent × receivers of each).
    pub expected: u64,
    /// Packet deliveries observed by the simulated viewers.
    pub delivered: u64,
    /// Deliveries per second over the traffic phase.
    pub delivered_per_sec: f64,
    /// Sender → viewer latency percentiles, milliseconds.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
    /// Worst case.
    pub max_ms: f64,
    /// The relay's own arrival → socket-handoff latency, p50 upper bucket bound, milliseconds.
    pub relay_p50_ms: f64,
    /// Same, p99.
    pub relay_p99_ms: f64,
    /// Sequence gaps seen by viewers (packets they never got).
    pub viewer_gaps: u64,
    /// The relay's own drop counter.
    pub server_drops: u64,
    /// Relay RSS before anything connected, KiB.
    pub rss_start_kib: u64,
    /// Relay RSS with the idle viewers connected, KiB.
    pub rss_idle_kib: u64,
    /// Relay RSS at the end of the traffic phase, KiB.
    pub rss_end_kib: u64,
    /// Relay RSS sampled during the traffic phase (ten samples), KiB: flat means bounded.
    pub rss_samples_kib: Vec<u64>,
    /// (rss_idle - rss_start) / idle viewers, bytes.
    pub bytes_per_idle_viewer: Option<f64>,
    /// Connections that failed to open.
    pub connect_failures: u64,
    /// Seconds the traffic phase lasted.
    pub traffic_seconds: f64,
}

/// Why the bench could not run.
#[derive(Debug, Error)]
pub enum BenchError {
    /// A client could not connect.
    #[error("connecting: {0}")]
    Connect(#[from] ClientError),
    /// Reading the relay's metrics failed.
    #[error("reading {0}: {1}")]
    Metrics(String, std::io::Error),
}

/// Resident set size of process `pid` (KiB), from /proc.
pub fn rss_kib(pid: u32) -> u64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    s.lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(0)
}

fn now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// GETs `path` from `addr` (HOST:PORT) with a bare HTTP/1.1 request; returns the body.
pub async fn http_get(addr: &str, path: &str) -> std::io::Result<String> {
    let mut s = tokio::net::TcpStream::connect(addr).await?;
    s.write_all(format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").as_bytes())
        .await?;
    let mut buf = Vec::new();
    s.read_to_end(&mut buf).await?;
    let text = String::from_utf8_lossy(&buf).to_string();
    Ok(text.split_once("\r\n\r\n").map(|(_, b)| b.to_string()).unwrap_or_default())
}

// The client reads the relay's `/metrics` as text rather than linking the relay.
use relay_proto::prom::sample;

/// Upper bound (ms) of the relay-latency bucket holding quantile `q`, from Prometheus text.
pub fn histogram_quantile_ms(text: &str, q: f64) -> f64 {
    let buckets = relay_proto::prom::buckets(text, "salam_relay_latency_seconds");
    let total = buckets.last().map_or(0.0, |b| b.1);
    if total <= 0.0 {
        return f64::NAN;
    }
    buckets.iter().find(|b| b.1 >= q * total).map_or(f64::NAN, |b| b.0 * 1000.0)
}

struct Shared {
    hist: Vec<AtomicU32>,
    max_us: AtomicU64,
    delivered: AtomicU64,
    gaps: AtomicU64,
}

impl Shared {
    fn record(&self, lat_us: u64) {
        let i = ((lat_us / BUCKET_US) as usize).min(BUCKETS - 1);
        self.hist[i].fetch_add(1, Relaxed);
        self.max_us.fetch_max(lat_us, Relaxed);
        self.delivered.fetch_add(1, Relaxed);
    }

    fn percentile_ms(&self, p: f64) -> f64 {
        let counts: Vec<u64> = self.hist.iter().map(|c| u64::from(c.load(Relaxed))).collect();
        let total: u64 = counts.iter().sum();
        if total == 0 {
            return f64::NAN;
        }
        let want = ((total as f64) * p).ceil().max(1.0) as u64;
        let mut cum = 0;
        for (i, c) in counts.iter().enumerate() {
            cum += c;
            if cum >= want {
                return ((i as u64 + 1) * BUCKET_US) as f64 / 1000.0;
            }
        }
        f64::NAN
    }
}

/// Reads relayed packets until `streams` End packets (or the socket closes).
async fn receive<S>(mut rx: S, shared: Arc<Shared>, streams: usize)
where
    S: futures_util::Stream<Item = Result<Message, tokio_tungstenite::tungstenite::Error>> + Unpin,
{
    let mut next: std::collections::HashMap<u32, u32> = std::collections::HashMap::new();
    let mut ended = 0;
    while let Some(Ok(m)) = rx.next().await {
        let Message::Binary(b) = m else {
            if matches!(m, Message::Close(_)) {
                break;
            }
            continue;
        };
        let Some((sid, raw)) = split_packet(&b) else { continue };
        match Packet::decode(raw) {
            Ok(Packet::Frame(f)) => {
                let Some((n, sent_us)) = stamp_of(&f.payload) else { continue };
                shared.record(now_us().saturating_sub(sent_us));
                if let Some(&e) = next.get(&sid)
                    && n > e
                {
                    shared.gaps.fetch_add(u64::from(n - e), Relaxed);
                }
                next.insert(sid, n + 1);
            }
            Ok(Packet::End { .. }) => {
                ended += 1;
                if ended >= streams {
                    break;
                }
            }
            _ => {}
        }
    }
}

async fn open(t: Target) -> Result<WsStream, ClientError> {
    let mut ws = connect(&t).await?;
    // Wait for the welcome so the join is complete before traffic starts.
    while let Some(Ok(m)) = ws.next().await {
        if matches!(m, Message::Text(_)) {
            break;
        }
    }
    Ok(ws)
}

async fn open_many(targets: Vec<Target>, concurrency: usize, failures: &AtomicU64) -> Vec<WsStream> {
    let mut out = Vec::with_capacity(targets.len());
    for chunk in targets.chunks(concurrency.max(1)) {
        let mut set = JoinSet::new();
        for t in chunk {
            set.spawn(open(t.clone()));
        }
        while let Some(r) = set.join_next().await {
            match r {
                Ok(Ok(ws)) => out.push(ws),
                _ => {
                    failures.fetch_add(1, Relaxed);
                }
            }
        }
    }
    out
}

/// The stream header the load generators publish: a relay only forwards
/// it, so its codec bytes are filler.
pub fn header() -> Packet {
    Packet::Header(StreamHeader {
        fps: 30.0,
        width: 640,
        height: 480,
        epoch_us: now_us(),
        codec: vec![0; 64],
        audio: None,
    })
}

/// Bytes of a load-generator payload that carry its number and send time.
const STAMP: usize = 12;

/// A load-generator frame packet: the relay never decodes payloads, so the
/// payload carries the packet's running number (u32) and send time (µs,
/// u64), little endian, then filler up to `payload` bytes.
pub fn stamped_frame(n: u32, keyint: u32, payload: usize) -> Packet {
    let mut p = Vec::with_capacity(payload.max(STAMP));
    p.extend(n.to_le_bytes());
    p.extend(now_us().to_le_bytes());
    p.resize(payload.max(STAMP), 0x5a);
    let start = if n.is_multiple_of(keyint.max(1)) { Start::Intra(n) } else { Start::After(0) };
    Packet::Frame(FramePacket { seq: (n % 32) as u8, start, face_lost: false, count: 1, payload: p })
}

/// The number and send time [`stamped_frame`] put in a payload.
fn stamp_of(payload: &[u8]) -> Option<(u32, u64)> {
    let n = u32::from_le_bytes(payload.get(..4)?.try_into().ok()?);
    let t = u64::from_le_bytes(payload.get(4..STAMP)?.try_into().ok()?);
    Some((n, t))
}

/// One relay process under test.
#[derive(Debug, Clone)]
pub struct Node {
    /// HOST:PORT it listens on.
    pub addr: String,
    /// Its process id, for RSS.
    pub pid: u32,
}

/// Summed RSS of the relay processes, KiB.
fn nodes_rss_kib(nodes: &[Node]) -> u64 {
    nodes.iter().map(|n| rss_kib(n.pid)).sum()
}

/// Where Debian puts `nats-server` (`/usr/sbin`, often not on a user's PATH), or PATH.
pub fn nats_server_binary() -> Option<std::path::PathBuf> {
    let path =
        std::env::var_os("PATH").map(|p| std::env::split_paths(&p).collect::<Vec<_>>()).unwrap_or_default();
    path.into_iter()
        .chain(["/usr/sbin".into(), "/usr/bin".into()])
        .map(|d| d.join("nats-server"))
        .find(|p| p.is_file())
}

/// Starts `nats-server` on loopback `port` (core NATS, no config file) and
/// waits until it accepts connections; the caller owns (and kills) the child.
pub fn spawn_nats_server(bin: &std::path::Path, port: u16) -> std::io::Result<std::process::Child> {
    let mut child = std::process::Command::new(bin)
        .args(["-a", "127.0.0.1", "-p", &port.to_string()])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()?;
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if t0.elapsed() > Duration::from_secs(10) || child.try_wait()?.is_some() {
            let _ = child.kill();
            let _ = child.wait();
            return Err(std::io::Error::other(format!("nats-server did not listen on 127.0.0.1:{port}")));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(child)
}

/// Runs the bench against relay `nodes` (one, or several joined on NATS):
/// publishers on the first node, viewers spread over all of them in turn.
/// RSS is summed over the nodes, drops too; relay latency is the worst node's.
pub async fn run(
    nodes: &[Node],
    o: &BenchOptions,
    progress: &(dyn Fn(String) + Sync),
) -> Result<BenchReport, BenchError> {
    if nodes.is_empty() {
        return Ok(BenchReport::default());
    }
    let target = |node: usize, room: String, role| Target {
        server: format!("ws://{}", nodes[node % nodes.len()].addr),
        room,
        token: None,
        role: Some(role),
        name: None,
        ca: None,
    };
    let mut r = BenchReport { rss_start_kib: nodes_rss_kib(nodes), ..BenchReport::default() };
    let failures = AtomicU64::new(0);

    if o.idle > 0 {
        progress(format!("connecting {} idle viewers", o.idle));
        let idle = open_many(
            (0..o.idle).map(|_| target(0, "idle".into(), Role::View)).collect(),
            o.concurrency,
            &failures,
        )
        .await;
        // Idle viewers still answer pings, as real ones would.
        let mut readers = JoinSet::new();
        for ws in idle {
            readers.spawn(async move {
                let mut ws = ws;
                while let Some(Ok(_)) = ws.next().await {}
            });
        }
        tokio::time::sleep(Duration::from_secs(2)).await;
        r.rss_idle_kib = nodes_rss_kib(nodes);
        r.bytes_per_idle_viewer =
            Some((r.rss_idle_kib.saturating_sub(r.rss_start_kib) * 1024) as f64 / o.idle.max(1) as f64);
        readers.abort_all();
        while readers.join_next().await.is_some() {}
        tokio::time::sleep(Duration::from_millis(500)).await;
    }

    let shared = Arc::new(Shared {
        hist: (0..BUCKETS).map(|_| AtomicU32::new(0)).collect(),
        max_us: AtomicU64::new(0),
        delivered: AtomicU64::new(0),
        gaps: AtomicU64::new(0),
    });
    progress(format!("connecting {} rooms × ({} publishers + {} viewers)", o.rooms, o.publishers, o.viewers));
    let mut viewer_targets = Vec::new();
    let mut pub_targets = Vec::new();
    for room in 0..o.rooms {
        for v in 0..o.viewers {
            viewer_targets.push(target(v, format!("bench-{room}"), Role::View));
        }
        for _ in 0..o.publishers {
            pub_targets.push(target(0, format!("bench-{room}"), Role::Publish));
        }
    }
    let viewers = open_many(viewer_targets, o.concurrency, &failures).await;
    let publishers = open_many(pub_targets, o.concurrency, &failures).await;
    let mut readers = JoinSet::new();
    for ws in viewers {
        readers.spawn(receive(ws, shared.clone(), o.publishers));
    }
    let sent = Arc::new(AtomicU64::new(0));
    let start = tokio::time::Instant::now() + Duration::from_millis(500);
    let traffic = Duration::from_secs_f64(o.seconds.max(0.0));
    let period = Duration::from_secs_f64(1.0 / o.rate.max(0.001));
    let mut pubs = JoinSet::new();
    for (k, ws) in publishers.into_iter().enumerate() {
        let (mut tx, rx) = ws.split();
        if o.publishers > 1 {
            readers.spawn(receive(rx, shared.clone(), o.publishers - 1));
        }
        let (sent, keyint, payload) = (sent.clone(), o.keyint.max(1), o.payload);
        pubs.spawn(async move {
            if tx.send(Message::binary(header().encode())).await.is_err() {
                return;
            }
            // Spread publishers over the period so rooms do not all fire at once.
            let offset = period.mul_f64((k % 97) as f64 / 97.0);
            let mut tick = tokio::time::interval_at(start + offset, period);
            let end = start + offset + traffic;
            let mut seq = 0u32;
            loop {
                let t = tick.tick().await;
                if t >= end {
                    break;
                }
                let p = stamped_frame(seq, keyint, payload);
                if tx.send(Message::binary(p.encode())).await.is_err() {
                    return;
                }
                sent.fetch_add(1, Relaxed);
                seq += 1;
            }
            let _ =
                tx.send(Message::binary(Packet::End { seq: (seq % 32) as u8, frames: seq }.encode())).await;
            // Keep the connection until the bench ends so the peer's End still reaches our reader.
            std::future::pending::<()>().await;
        });
    }
    progress(format!("traffic for {:.0} s at {} packets/s per publisher", o.seconds, o.rate));
    let t0 = Instant::now();
    let step = traffic / 10;
    for i in 1..=10 {
        tokio::time::sleep_until(start + step * i).await;
        r.rss_samples_kib.push(nodes_rss_kib(nodes));
    }
    tokio::time::sleep_until(start + traffic + period).await;
    let traffic_s = t0.elapsed().as_secs_f64() - 0.5;
    r.rss_end_kib = nodes_rss_kib(nodes);
    progress("draining".into());
    let _ =
        tokio::time::timeout(Duration::from_secs(10), async { while readers.join_next().await.is_some() {} })
            .await;
    readers.abort_all();
    pubs.abort_all();
    while pubs.join_next().await.is_some() {}
    for n in nodes {
        let addr = &n.addr;
        let metrics = http_get(addr, "/metrics")
            .await
            .map_err(|e| BenchError::Metrics(format!("http://{addr}/metrics"), e))?;
        r.server_drops += sample(&metrics, "salam_drops_total").unwrap_or(f64::NAN) as u64;
        r.relay_p50_ms = r.relay_p50_ms.max(histogram_quantile_ms(&metrics, 0.5));
        r.relay_p99_ms = r.relay_p99_ms.max(histogram_quantile_ms(&metrics, 0.99));
    }
    r.sent = sent.load(Relaxed);
    let receivers_per_packet = (o.viewers + o.publishers.saturating_sub(1)) as u64;
    r.expected = r.sent * receivers_per_packet;
    r.delivered = shared.delivered.load(Relaxed);
    r.traffic_seconds = traffic_s.max(1e-3);
    r.delivered_per_sec = r.delivered as f64 / r.traffic_seconds;
    r.p50_ms = shared.percentile_ms(0.5);
    r.p99_ms = shared.percentile_ms(0.99);
    r.max_ms = shared.max_us.load(Relaxed) as f64 / 1000.0;
    r.viewer_gaps = shared.gaps.load(Relaxed);
    r.connect_failures = failures.load(Relaxed);
    Ok(r)
}

#[cfg(test)]
mod tests {
    #[test]
    fn quantile_from_buckets() {
        let m = server::metrics::Metrics::default();
        for us in [50u64, 60, 70, 3000] {
            m.observe_latency(std::time::Duration::from_micros(us));
        }
        let t = m.render(0, 0);
        assert_eq!(super::histogram_quantile_ms(&t, 0.5), 0.1);
        assert_eq!(super::histogram_quantile_ms(&t, 0.99), 5.0);
    }

    #[test]
    fn sample_reads_the_relay_text() {
        let m = server::metrics::Metrics::default();
        let t = m.render(0, 0);
        assert_eq!(super::sample(&t, "salam_drops_total"), Some(0.0));
        assert_eq!(super::sample("salam_drops_total 7\n", "salam_drops_total"), Some(7.0));
        assert_eq!(super::sample("salam_drops_total_x 7\n", "salam_drops_total"), None);
    }
}
