//! Golden-image tests: the neutral mesh and a peak-expression frame (the
//! widest mouth opening of the bundled sample), as the cartoon and in
//! texture mode, independent and mirrored. Expected PNGs live in
//! `tests/golden/`; regenerate them with `SALAM_REGEN_GOLDEN=1`.

use fap::Tracks;
use image::RgbImage;
use receiver::{FaceModel, Mode, RenderOptions, Texture, render};
use std::path::PathBuf;

const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");
/// Frame (1-based) of the widest mouth opening in the sample.
const PEAK: usize = 69;
/// Rendered at half size: exercises scaling and keeps the files small.
const W: u32 = 320;
const H: u32 = 245;

fn golden(name: &str, img: &RgbImage) {
    let path =
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden")).join(format!("{name}.png"));
    if std::env::var_os("SALAM_REGEN_GOLDEN").is_some() {
        img.save(&path).unwrap();
        eprintln!("regenerated {}", path.display());
        return;
    }
    let want = image::open(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (run with SALAM_REGEN_GOLDEN=1 to create)", path.display()))
        .to_rgb8();
    assert_eq!(want.dimensions(), img.dimensions(), "{name}: size");
    let mut sum = 0u64;
    let mut big = 0usize;
    for (a, b) in want.as_raw().iter().zip(img.as_raw()) {
        let d = a.abs_diff(*b);
        sum += u64::from(d);
        if d > 8 {
            big += 1;
        }
    }
    let n = want.as_raw().len();
    let mean = sum as f64 / n as f64;
    if mean > 0.5 || big * 200 > n {
        let got = std::env::temp_dir().join(format!("salam-golden-{name}.png"));
        img.save(&got).unwrap();
        panic!(
            "{name}: differs from the golden image (mean |d| {mean:.3}, {big} values off by > 8); got {}",
            got.display()
        );
    }
}

fn setup(mode: Mode) -> (FaceModel, Tracks, Texture) {
    let t = Tracks::from_json(&std::fs::read_to_string(format!("{SAMPLE}/fcp_gt.json")).unwrap()).unwrap();
    let key = image::open(format!("{SAMPLE}/frames/000001.jpg")).unwrap();
    let model = FaceModel::from_neutral(&t.frames[0], key.width(), key.height(), mode).unwrap();
    (model, t, Texture::from_image(&key))
}

#[test]
fn neutral_cartoon_with_wireframe() {
    let (model, _, _) = setup(Mode::Independent);
    let opts = RenderOptions { wireframe: true, ..Default::default() };
    golden("neutral_cartoon_wire", &render::cartoon(model.neutral_mesh(), W, H, &opts));
}

#[test]
fn peak_cartoon_both_modes() {
    for (mode, name) in [(Mode::Independent, "peak_cartoon"), (Mode::Mirrored, "peak_cartoon_mirrored")] {
        let (model, t, _) = setup(mode);
        golden(name, &render::cartoon(&model.pose(&t.frames[PEAK - 1]), W, H, &RenderOptions::default()));
    }
}

#[test]
fn neutral_and_peak_textured() {
    let (model, t, tex) = setup(Mode::Independent);
    let opts = RenderOptions::default();
    golden(
        "neutral_textured",
        &render::textured(model.neutral_mesh(), model.neutral_mesh(), &tex, W, H, &opts),
    );
    golden(
        "peak_textured",
        &render::textured(&model.pose(&t.frames[PEAK - 1]), model.neutral_mesh(), &tex, W, H, &opts),
    );
    let (mir, _, _) = setup(Mode::Mirrored);
    golden(
        "peak_textured_mirrored",
        &render::textured(&mir.pose(&t.frames[PEAK - 1]), mir.neutral_mesh(), &tex, W, H, &opts),
    );
}

#[test]
fn neutral_texture_reproduces_the_keyframe() {
    // Warping the keyframe by the identity must give the keyframe back
    // (except the zero-area mouth inside): this checks the pixel convention.
    let (model, _, tex) = setup(Mode::Independent);
    let key = image::open(format!("{SAMPLE}/frames/000001.jpg")).unwrap().to_rgb8();
    let img = render::textured(
        model.neutral_mesh(),
        model.neutral_mesh(),
        &tex,
        key.width(),
        key.height(),
        &Default::default(),
    );
    let diff: u64 = key.as_raw().iter().zip(img.as_raw()).map(|(a, b)| u64::from(a.abs_diff(*b))).sum();
    let mean = diff as f64 / key.as_raw().len() as f64;
    assert!(mean < 0.2, "identity warp changed the picture: mean |d| {mean}");
}

#[test]
fn documentation_picture_is_current() {
    // docs/neutral_mesh.svg documents the triangulation; it must match the code.
    let (model, _, _) = setup(Mode::Independent);
    let svg = render::mesh_svg(model.neutral_mesh());
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/neutral_mesh.svg");
    if std::env::var_os("SALAM_REGEN_GOLDEN").is_some() {
        std::fs::write(path, &svg).unwrap();
        let png = concat!(env!("CARGO_MANIFEST_DIR"), "/docs/neutral_cartoon.png");
        let opts = RenderOptions { wireframe: true, ..Default::default() };
        render::cartoon(model.neutral_mesh(), 640, 490, &opts).save(png).unwrap();
        return;
    }
    let have = std::fs::read_to_string(path).unwrap();
    assert!(have == svg, "{path} is stale: run the tests with SALAM_REGEN_GOLDEN=1");
}
