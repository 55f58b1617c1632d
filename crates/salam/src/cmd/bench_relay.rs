//! `salam bench relay`: starts `salam serve` as a child on loopback, drives it
//! with simulated publishers and viewers (in this process), and prints
//! delivered packets/s, sender → viewer latency, drops and the relay's RSS.
//! With `--nodes N` it then runs the same load on N nodes joined on NATS
//! (publishers on the first, viewers spread over all), so the two compare in
//! one run.

use anyhow::Context;
use client::loadgen::{BenchOptions, BenchReport, Node, run as bench};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

/// Arguments of `salam bench relay`.
#[derive(clap::Args)]
pub struct Args {
    /// Rooms.
    #[arg(long, default_value_t = 1)]
    rooms: usize,
    /// Pure viewers per room.
    #[arg(long, default_value_t = 100)]
    viewers: usize,
    /// Publishers per room (2 = two-party calls: each views the other).
    #[arg(long, default_value_t = 1)]
    publishers: usize,
    /// Seconds of traffic.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// Packets per second per publisher.
    #[arg(long, default_value_t = 30.0)]
    rate: f64,
    /// Payload bytes per packet.
    #[arg(long, default_value_t = 16)]
    payload: usize,
    /// Idle viewers connected first to measure relay memory per idle viewer.
    #[arg(long, default_value_t = 0)]
    idle: usize,
    /// Worker threads of each relay child (default: one per core).
    #[arg(long)]
    relay_threads: Option<usize>,
    /// Also run the load on this many relay nodes joined on NATS, after the one-node run.
    #[arg(long, default_value_t = 1)]
    nodes: usize,
    /// NATS server for `--nodes` (default: start Debian's nats-server on a free loopback port).
    #[arg(long, value_name = "URL")]
    nats: Option<String>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

/// Stops the child relay however the bench ends.
struct Child(std::process::Child);

impl Drop for Child {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Sockets the bench opens to one node at most.
fn total_connections(args: &Args) -> usize {
    args.rooms * (args.viewers + args.publishers) + args.idle
}

/// Starts one `salam serve` child on a free loopback port, on NATS if `nats` is set.
fn spawn_relay(args: &Args, nats: Option<&str>) -> anyhow::Result<(Child, Node)> {
    let exe = std::env::current_exe().context("locating the salam binary")?;
    let mut cmd = Command::new(exe);
    cmd.arg("serve");
    if let Some(n) = args.relay_threads {
        cmd.args(["--threads", &n.to_string()]);
    }
    if let Some(url) = nats {
        cmd.args(["--nats", url]);
    }
    let mut child = Child(
        cmd.args(["--addr", "127.0.0.1:0"])
            .args(["--max-participants", &(args.viewers + args.publishers + args.idle + 16).to_string()])
            .args(["--max-rooms", &(args.rooms + 16).to_string()])
            // Every simulated client comes from 127.0.0.1; the other limits stay at their defaults.
            .args(["--max-connections-per-addr", &(total_connections(args) + 16).to_string()])
            .args(["--max-packets-per-sec", &((args.rate * 4.0).ceil() as u64 + 50).to_string()])
            .env("SALAM_LOG", "error")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .context("starting salam serve")?,
    );
    let pid = child.0.id();
    let stdout = child.0.stdout.take().context("no stdout from salam serve")?;
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).context("reading the relay's address")?;
    let addr =
        line.trim().strip_prefix("listening on http://").context("relay did not report its address")?;
    let node = Node { addr: addr.to_string(), pid };
    Ok((child, node))
}

/// Waits until every node says its NATS connection is up.
async fn wait_connected(nodes: &[Node]) -> anyhow::Result<()> {
    for n in nodes {
        let t0 = std::time::Instant::now();
        while !client::loadgen::http_get(&n.addr, "/healthz")
            .await
            .unwrap_or_default()
            .contains("nats: connected")
        {
            anyhow::ensure!(t0.elapsed().as_secs() < 10, "relay {} did not connect to NATS", n.addr);
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
    }
    Ok(())
}

/// Runs `salam bench relay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.nodes >= 1, "--nodes must be at least 1");
    let total = total_connections(&args);
    let opts = BenchOptions {
        rooms: args.rooms,
        viewers: args.viewers,
        publishers: args.publishers,
        seconds: args.seconds,
        rate: args.rate,
        payload: args.payload,
        idle: args.idle,
        ..BenchOptions::default()
    };
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    // The phase and the time in it (a terminal only: indicatif draws nothing into a pipe).
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_style(
        indicatif::ProgressStyle::with_template("bench relay {spinner} {msg} [{elapsed}]")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let progress = |m: String| bar.set_message(m);

    let (child, node) = spawn_relay(&args, None)?;
    eprintln!("relay pid {} on {}; {total} connections (ulimit -n must exceed that)", node.pid, node.addr);
    let one = rt.block_on(bench(&[node], &opts, &progress))?;
    drop(child);
    let mut reports = vec![("1 node".to_string(), one)];

    if args.nodes > 1 {
        // A NATS server of our own unless one was given.
        let mut nats_child = None;
        let url = match &args.nats {
            Some(u) => u.clone(),
            None => {
                let bin = client::loadgen::nats_server_binary()
                    .context("--nodes needs nats-server (apt-get install nats-server) or --nats URL")?;
                let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
                nats_child = Some(Child(
                    client::loadgen::spawn_nats_server(&bin, port).context("starting nats-server")?,
                ));
                format!("nats://127.0.0.1:{port}")
            }
        };
        let mut children = Vec::new();
        let mut nodes = Vec::new();
        for _ in 0..args.nodes {
            let (c, n) = spawn_relay(&args, Some(&url))?;
            children.push(c);
            nodes.push(n);
        }
        rt.block_on(wait_connected(&nodes))?;
        eprintln!(
            "{} relay nodes on NATS {url}: {:?}",
            nodes.len(),
            nodes.iter().map(|n| &n.addr).collect::<Vec<_>>()
        );
        let many = rt.block_on(bench(&nodes, &opts, &progress))?;
        drop(children);
        drop(nats_child);
        reports.push((format!("{} nodes", args.nodes), many));
    }
    bar.finish_and_clear();
    if args.json {
        let map: serde_json::Map<String, serde_json::Value> = reports
            .iter()
            .map(|(k, r)| Ok((k.clone(), serde_json::to_value(r)?)))
            .collect::<serde_json::Result<_>>()?;
        println!("{}", serde_json::to_string_pretty(&map)?);
        return Ok(());
    }
    println!(
        "rooms {} × (publishers {} + viewers {}), {} packets/s per publisher",
        args.rooms, args.publishers, args.viewers, args.rate
    );
    for (label, r) in &reports {
        print_report(label, r, &args);
    }
    Ok(())
}

fn print_report(label: &str, r: &BenchReport, args: &Args) {
    println!("[{label}] {:.1} s of traffic", r.traffic_seconds);
    println!(
        "  delivered {} of {} ({:.0} packets/s); latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        r.delivered, r.expected, r.delivered_per_sec, r.p50_ms, r.p99_ms, r.max_ms
    );
    println!(
        "  relay-internal latency (arrival → socket): p50 ≤ {} ms, p99 ≤ {} ms",
        r.relay_p50_ms, r.relay_p99_ms
    );
    println!(
        "  drops: relay {}, gaps seen by viewers {}; connect failures {}",
        r.server_drops, r.viewer_gaps, r.connect_failures
    );
    println!(
        "  relay RSS (all nodes): start {} KiB, end {} KiB; during traffic {:?} KiB",
        r.rss_start_kib, r.rss_end_kib, r.rss_samples_kib
    );
    if let Some(b) = r.bytes_per_idle_viewer {
        println!(
            "  idle: {} viewers → RSS {} KiB = {:.1} KiB per idle viewer",
            args.idle,
            r.rss_idle_kib,
            b / 1024.0
        );
    }
}
