//! Cost of the patch chooser's render-and-compare per frame
//! (`sender::patches::Chooser::frame`: render what the receivers draw, compare
//! the mouth and the eyes with the camera, take a patch when one stays wrong)
//! on the bundled sample (640×490), which `salam send` would add to every
//! frame. Real time at 30 fps on one core leaves 33 ms per frame for the
//! tracker and this together.
//!
//! `cargo bench -p sender --bench patches`

use criterion::{Criterion, criterion_group, criterion_main};
use fap::codec::{Encoder, Params, decode_packets};
use fap::packet::Packet;
use sender::input::FrameSource;
use sender::patches::{Chooser, Params as PatchParams};
use std::path::Path;

fn bench(c: &mut Criterion) {
    let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let t = fap::Tracks::from_json(&std::fs::read_to_string(seq.join("fcp_gt.json")).unwrap()).unwrap();
    let camera: Vec<Vec<f32>> = FrameSource::open(seq).unwrap().map(|f| f.unwrap().data).collect();
    let first = image::open(seq.join("frames/000001.jpg")).unwrap();
    let blob =
        sender::keyframe::keyframe(&first, &t.frames[0], sender::keyframe::KEYFRAME_BUDGET).unwrap().encode();
    let mut enc = Encoder::new(Params::default(), &t.frames[0], 25.0, 640, 490);
    let mut packets = vec![enc.header()];
    for (k, f) in t.frames.iter().enumerate() {
        packets.extend(enc.push(f, None, k as u64 * 40_000));
    }
    packets.extend(enc.finish());
    let Packet::Header(h) = &packets[0] else { panic!("header first") };
    let (_, decoded) = decode_packets(&packets).unwrap();
    let mut chooser = Chooser::new(h, &blob, PatchParams::default()).unwrap();
    let mut k = 0;
    c.bench_function("patch_chooser_frame_640x490", |b| {
        b.iter(|| {
            let i = k % decoded.len().min(camera.len());
            k += 1;
            chooser.frame(&decoded[i], &camera[i]).unwrap()
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
