//! Speed of the tracker alone (no decoding): one `Tracker::track` call on a
//! 640×490 frame, 29 points out, for both methods. Target: ≥ 2,000 frames/s
//! on one core for the default method.
//!
//! Two cases per clip: `default` cycles 60 decoded frames (75 MB, more than
//! the last-level cache), so every frame arrives cold from memory — the
//! worst case; `default_fresh` makes a fresh copy of the next frame before
//! each call (not timed), so it arrives as `salam track` and `salam send`
//! hand it over: a new buffer, just written by the decoding thread.
//!
//! `cargo bench -p sender --bench tracker`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use sender::{Method, Tracker, init::load_init, input::FrameSource};
use std::path::Path;

fn bench(c: &mut Criterion) {
    // The bundled synthetic sample, and the real 640×490 clip when ../shared is there.
    let sample = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let real = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data/real/lp_d13"));
    let mut g = c.benchmark_group("track_640x490");
    g.throughput(Throughput::Elements(1));
    for (clip, seq) in [("sample", sample), ("lp_d13", real)] {
        if !seq.is_dir() {
            eprintln!("skipping {clip}: {} not found", seq.display());
            continue;
        }
        // Decoded up front: the bench measures tracking, not JPEG.
        let frames: Vec<_> = FrameSource::open(seq).unwrap().take(60).map(|f| f.unwrap()).collect();
        let init = load_init(&seq.join("fcp_init.json"), frames[0].width, frames[0].height).unwrap();
        bench_clip(&mut g, clip, &frames, &init);
    }
    g.finish();
}

fn bench_clip(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    clip: &str,
    frames: &[sender::input::Frame],
    init: &fap::FcpSet,
) {
    g.bench_function(format!("{clip}/default_fresh"), |b| {
        let mut t = Tracker::new(Method::Default, &frames[0], init);
        let mut k = 1;
        let mut fresh = frames[1].clone();
        b.iter_custom(|iters| {
            let mut timed = std::time::Duration::ZERO;
            for _ in 0..iters {
                fresh.clone_from(&frames[k]);
                k = if k + 1 < frames.len() { k + 1 } else { 1 };
                let start = std::time::Instant::now();
                std::hint::black_box(t.track(&fresh));
                timed += start.elapsed();
            }
            timed
        });
    });
    for (name, method) in [("default", Method::Default), ("paper", Method::Paper)] {
        g.bench_function(format!("{clip}/{name}"), |b| {
            let mut t = Tracker::new(method, &frames[0], init);
            let mut k = 1;
            b.iter(|| {
                let out = t.track(&frames[k]);
                // Loop the clip; the jump back to frame 2 is one large motion per lap.
                k = if k + 1 < frames.len() { k + 1 } else { 1 };
                out
            });
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
