//! Automatic-initialisation speed in CPU time (the criterion bench
//! `benches/init.rs` measures wall time, which a busy shared machine
//! inflates): detection + fit on the bundled sample's first frame cut to
//! 640×480, N times. `cargo run --release -p sender --example init_speed -- [N]`

use sender::input::{Frame, FrameSource};
use std::path::Path;

#[path = "common/cpu.rs"]
mod cpu;
use cpu::cpu_seconds;

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|v| v.parse().ok()).unwrap_or(50);
    let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let f = FrameSource::open(seq).unwrap().next().unwrap().unwrap();
    let data =
        (5..485).flat_map(|y| (0..640).map(move |x| (x, y))).map(|(x, y)| f.at_clamped(x, y)).collect();
    let frame = Frame::new(640, 480, data).unwrap();
    sender::auto_init(&frame, None).unwrap();
    let (c0, w0) = (cpu_seconds(), std::time::Instant::now());
    for _ in 0..n {
        std::hint::black_box(sender::auto_init(&frame, None).unwrap());
    }
    let (cpu, wall) = (cpu_seconds() - c0, w0.elapsed().as_secs_f64());
    println!(
        "detect + fit, 640x480: {:.1} ms CPU, {:.1} ms wall per frame ({n} runs)",
        1e3 * cpu / n as f64,
        1e3 * wall / n as f64
    );
}
