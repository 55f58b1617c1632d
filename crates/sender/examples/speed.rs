//! Tracker-only speed without criterion, reading the process CPU time so a
//! busy machine does not inflate the number (criterion measures wall time):
//! `cargo run --release -p sender --example speed -- SEQ [N] [--paper] [--params JSON]`

use sender::{Method, Tracker, init::load_init, input::FrameSource};
use std::path::PathBuf;

#[path = "common/cpu.rs"]
mod cpu;
use cpu::cpu_seconds;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seq = PathBuf::from(args.first().map(String::as_str).unwrap_or("data/sample/speech_salam"));
    let n: usize = args.get(1).and_then(|v| v.parse().ok()).unwrap_or(3000);
    let method = if args.iter().any(|a| a == "--paper") { Method::Paper } else { Method::Default };
    let frames: Vec<_> = FrameSource::open(&seq).unwrap().take(60).map(|f| f.unwrap()).collect();
    let init = load_init(&seq.join("fcp_init.json"), frames[0].width, frames[0].height).unwrap();
    let params = args
        .iter()
        .position(|a| a == "--params")
        .and_then(|i| args.get(i + 1))
        .map(|j| serde_json::from_str(j).unwrap_or_else(|e| panic!("--params: {e}")))
        .unwrap_or_default();
    let mut t = Tracker::with_params(method, &frames[0], &init, params);
    let (c0, w0) = (cpu_seconds(), std::time::Instant::now());
    let mut sink = 0f32;
    for k in 0..n {
        let (p, _) = t.track(&frames[1 + k % (frames.len() - 1)]);
        sink += p[0][0];
    }
    let (cpu, wall) = (cpu_seconds() - c0, w0.elapsed().as_secs_f64());
    println!(
        "{}: {n} frames, {:.0} frames/s per CPU second ({:.1} µs), {:.0} frames/s wall  [{sink:.0}]",
        seq.display(),
        n as f64 / cpu,
        1e6 * cpu / n as f64,
        n as f64 / wall
    );
}
