//! Render speed at 640x490 on one core: the cartoon model (target >= 200
//! frames/s) and texture mode (target >= 100 frames/s), posing included.
//! Uses the bundled sample (its frame 1 as keyframe, a mid-speech pose).
//! `pose_sane` / `pose_wild`: the cost of the fold guard alone.

use criterion::{Criterion, criterion_group, criterion_main};
use receiver::{FaceModel, Mode, RenderOptions, Texture, render};
use std::hint::black_box;

fn setup() -> (FaceModel, Vec<fap::FcpSet>, Texture) {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
    let tracks =
        fap::Tracks::from_json(&std::fs::read_to_string(format!("{dir}/fcp_gt.json")).unwrap()).unwrap();
    let key = image::open(format!("{dir}/frames/000001.jpg")).unwrap();
    let model =
        FaceModel::from_neutral(&tracks.frames[0], key.width(), key.height(), Mode::Independent).unwrap();
    (model, tracks.frames, Texture::from_image(&key))
}

fn bench(c: &mut Criterion) {
    let (model, frames, tex) = setup();
    let opts = RenderOptions::default();
    let mut k = 0usize;
    c.bench_function("cartoon_640x490", |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            let mesh = model.pose(&frames[k]);
            black_box(render::cartoon(&mesh, 640, 490, &opts))
        })
    });
    c.bench_function("textured_640x490", |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            let mesh = model.pose(&frames[k]);
            black_box(render::textured(&mesh, model.neutral_mesh(), &tex, 640, 490, &opts))
        })
    });
    // The fold guard: a sane pose costs one area check; a peer's nonsense
    // (crossed lids, lips swapped, a brow in the cheek) runs the corrections.
    c.bench_function("pose_sane", |b| {
        b.iter(|| {
            k = (k + 1) % frames.len();
            black_box(model.pose(&frames[k]))
        })
    });
    let mut wild = frames[0];
    (wild[5], wild[6]) = (wild[6], wild[5]);
    (wild[0], wild[1]) = (wild[1], wild[0]);
    wild[28][1] += 80.0;
    wild[21] = [600.0, 20.0];
    c.bench_function("pose_wild", |b| b.iter(|| black_box(model.pose(black_box(&wild)))));
}

criterion_group!(benches, bench);
criterion_main!(benches);
