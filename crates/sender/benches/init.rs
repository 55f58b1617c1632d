//! Speed of the automatic initialisation on one 640×480 frame: the face
//! detector alone, the fit alone, and both (`sender::auto_init`, what a
//! live call runs on its first frame and on re-initialisation). Target:
//! detection + fit ≤ 50 ms on one core.
//!
//! `cargo bench -p sender --bench init`

use criterion::{Criterion, criterion_group, criterion_main};
use sender::input::{Frame, FrameSource};
use std::path::Path;

/// The bundled sample's first frame (640×490) cut to 640×480 around the face.
fn frame() -> Frame {
    let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let f = FrameSource::open(seq).unwrap().next().unwrap().unwrap();
    let (w, h) = (640, 480);
    let mut data = Vec::with_capacity(w * h);
    for y in 5..5 + h {
        data.extend((0..w).map(|x| f.at_clamped(x as isize, y as isize)));
    }
    Frame::new(w, h, data).unwrap()
}

fn bench(c: &mut Criterion) {
    let f = frame();
    let model = sender::fit::FaceModel::builtin();
    let faces = sender::detect::detect(&f);
    assert_eq!(faces.len(), 1, "the sample has one face");
    let mut g = c.benchmark_group("init_640x480");
    g.bench_function("detect", |b| b.iter(|| sender::detect::detect(&f)));
    g.bench_function("fit", |b| b.iter(|| model.fit(&f, &faces[0])));
    g.bench_function("detect+fit", |b| b.iter(|| sender::auto_init(&f, None).unwrap()));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
