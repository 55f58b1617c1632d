//! `salam bench relay`: starts `salam serve` as a child on loopback, drives it
//! with simulated publishers and viewers (in this process), and prints
//! delivered packets/s, sender → viewer latency, drops and the relay's RSS.

use anyhow::Context;
use server::bench::{BenchOptions, run as bench};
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
    /// Worker threads of the relay child (default: one per core).
    #[arg(long)]
    relay_threads: Option<usize>,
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

/// Runs `salam bench relay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let total = args.rooms * (args.viewers + args.publishers) + args.idle;
    let exe = std::env::current_exe().context("locating the salam binary")?;
    let mut cmd = Command::new(exe);
    if let Some(n) = args.relay_threads {
        cmd.args(["serve", "--threads", &n.to_string()]);
    } else {
        cmd.arg("serve");
    }
    let mut child = Child(
        cmd.args(["--addr", "127.0.0.1:0"])
            .args(["--max-participants", &(args.viewers + args.publishers + args.idle + 16).to_string()])
            .args(["--max-rooms", &(args.rooms + 16).to_string()])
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
    let addr = addr.to_string();
    eprintln!("relay pid {pid} on {addr}; {total} connections (ulimit -n must exceed that)");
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
    let bar = indicatif::ProgressBar::new_spinner();
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let progress = |m: String| bar.set_message(m);
    let r = rt.block_on(bench(&addr, pid, &opts, &progress))?;
    bar.finish_and_clear();
    drop(child);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!(
        "rooms {} × (publishers {} + viewers {}), {} packets/s per publisher, {:.1} s",
        args.rooms, args.publishers, args.viewers, args.rate, r.traffic_seconds
    );
    println!(
        "delivered {} of {} ({:.0} packets/s); latency p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        r.delivered, r.expected, r.delivered_per_sec, r.p50_ms, r.p99_ms, r.max_ms
    );
    println!(
        "relay-internal latency (arrival → socket): p50 ≤ {} ms, p99 ≤ {} ms",
        r.relay_p50_ms, r.relay_p99_ms
    );
    println!(
        "drops: relay {}, gaps seen by viewers {}; connect failures {}",
        r.server_drops, r.viewer_gaps, r.connect_failures
    );
    println!(
        "relay RSS: start {} KiB, end {} KiB; during traffic {:?} KiB",
        r.rss_start_kib, r.rss_end_kib, r.rss_samples_kib
    );
    if let Some(b) = r.bytes_per_idle_viewer {
        println!(
            "idle: {} viewers → RSS {} KiB = {:.1} KiB per idle viewer",
            args.idle,
            r.rss_idle_kib,
            b / 1024.0
        );
    }
    Ok(())
}
