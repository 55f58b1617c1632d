//! Encode + decode speed (target ≥ 100,000 frames/s): the bundled sample's
//! 90 frames, looped to 1,000, through Encoder → packets → Decoder (FCPs
//! synthesised too), at 1 and 5 frames per packet; and the file encoder
//! (whole-clip look-ahead) with the same decode.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use fap::clip::Planner;
use fap::codec::{Decoder, Encoder, Params};
use fap::packet::Packet;
use std::hint::black_box;

fn frames() -> Vec<fap::FcpSet> {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../data/sample/speech_salam/fcp_gt.json"
    ))
    .expect("bundled sample");
    let t = fap::Tracks::from_json(&text).expect("bundled sample parses");
    t.frames.iter().cycle().take(1000).copied().collect()
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    let mut g = c.benchmark_group("codec");
    g.throughput(Throughput::Elements(frames.len() as u64));
    for k in [1u8, 5] {
        g.bench_function(format!("encode+decode/{k}fpp"), |b| {
            b.iter(|| {
                let mut enc = Encoder::new(
                    Params { frames_per_packet: k, ..Params::default() },
                    &frames[0],
                    25.0,
                    640,
                    490,
                );
                let Packet::Header(h) = enc.header() else { unreachable!() };
                let mut dec = Decoder::new(&h).expect("own header");
                let mut n = 0;
                for (i, f) in frames.iter().enumerate() {
                    if let Some(Packet::Frame(p)) = enc.push(f, None, i as u64 * 40_000) {
                        n += dec.decode(&p).expect("own packet").len();
                    }
                }
                if let Some(Packet::Frame(p)) = enc.flush() {
                    n += dec.decode(&p).expect("own packet").len();
                }
                black_box(n)
            })
        });
    }
    // The file encoder (whole-clip look-ahead, λ search included) and the
    // live encoder `salam send` runs (3 frames of look-ahead, the default
    // at 30 fps), each with the same decode.
    for (name, planner) in
        [("lookahead-encode+decode/1fpp", Planner::File), ("live-lag3-encode+decode/1fpp", Planner::Lag(3))]
    {
        g.bench_function(name, |b| {
            b.iter(|| {
                let (pk, _) = fap::clip::encode_clip(
                    &Params::default(),
                    &frames,
                    None,
                    25.0,
                    (640, 490),
                    None,
                    planner,
                );
                black_box(fap::codec::decode_packets(&pk).expect("own stream").1.len())
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
