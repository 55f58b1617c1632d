//! What the viewer sees (issue 29), through the real `salam` binary: a
//! colour clip gives a colour keyframe and a colour texture render, a grey
//! one stays grey, and the keyframe is the whole frame, so the render shows
//! the shoulders and the backdrop as they were and not a face in black.

use std::path::{Path, PathBuf};
use std::process::Command;

const SALAM: &str = env!("CARGO_BIN_EXE_salam");

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample/speech_salam")
}

fn workdir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("picture").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn salam(args: &[&str]) {
    let o = Command::new(SALAM).args(args).env_remove("SALAM_LOG").output().unwrap();
    assert!(o.status.success(), "salam {args:?}: {}", String::from_utf8_lossy(&o.stderr));
}

/// The sample's first `n` frames tinted warm (a colour clip: the grey
/// sample's luma in skin-like hues) as a sequence folder.
fn colour_clip(dir: &Path, n: usize) -> PathBuf {
    let seq = dir.join("colour");
    std::fs::create_dir_all(seq.join("frames")).unwrap();
    for name in ["fcp_init.json", "meta.json"] {
        std::fs::copy(sample().join(name), seq.join(name)).unwrap();
    }
    for k in 1..=n {
        let g = image::open(sample().join(format!("frames/{k:06}.jpg"))).unwrap().to_luma8();
        let rgb = image::RgbImage::from_fn(g.width(), g.height(), |x, y| {
            let v = f32::from(g.get_pixel(x, y)[0]);
            image::Rgb([(v * 1.0) as u8, (v * 0.78) as u8, (v * 0.62) as u8])
        });
        rgb.save(seq.join(format!("frames/{k:06}.jpg"))).unwrap();
    }
    seq
}

/// The keyframe blob of a .salam file, decoded.
fn keyframe_of(stream: &Path) -> (fap::packet::KeyframeImage, image::DynamicImage) {
    let packets = fap::container::read(&std::fs::read(stream).unwrap()).unwrap();
    let blob = fap::packet::keyframe(&packets).expect("a keyframe in the stream");
    let k = fap::packet::KeyframeImage::decode(&blob).unwrap();
    let img = image::load_from_memory(&k.jpeg).unwrap();
    (k, img)
}

/// Mean |R − B| over the image: 0 for grey.
fn chroma(img: &image::RgbImage) -> f64 {
    img.pixels().map(|p| f64::from(p[0].abs_diff(p[2]))).sum::<f64>() / f64::from(img.width() * img.height())
}

#[test]
fn a_colour_clip_gives_a_colour_keyframe_and_a_colour_render_of_the_whole_frame() {
    let dir = workdir("colour");
    let seq = colour_clip(&dir, 8);
    let stream = dir.join("call.salam");
    let out = dir.join("render");
    salam(&["encode", seq.to_str().unwrap(), "--keyframe", "--out", stream.to_str().unwrap()]);
    let (k, img) = keyframe_of(&stream);
    assert!(img.color().has_color(), "the keyframe JPEG is {:?}", img.color());
    assert!(chroma(&img.to_rgb8()) > 15.0, "keyframe chroma {}", chroma(&img.to_rgb8()));
    assert_eq!(k.rect, [0, 0, 640, 490], "the keyframe covers the whole frame");
    assert!(k.jpeg.len() <= 12 * 1024, "{} bytes", k.jpeg.len());
    salam(&["render", stream.to_str().unwrap(), "--texture", "--out", out.to_str().unwrap()]);
    let frame = image::open(out.join("000005.png")).unwrap().to_rgb8();
    assert!(chroma(&frame) > 15.0, "render chroma {}", chroma(&frame));
    // Far from the face (the bottom corners: shoulders and backdrop) the
    // render is the source picture, not black and not a cartoon colour.
    let real = image::open(seq.join("frames/000005.jpg")).unwrap().to_rgb8();
    for (x, y) in [(8, 480), (630, 480), (8, 8), (630, 8)] {
        let (a, b) = (frame.get_pixel(x, y), real.get_pixel(x, y));
        let d: u32 = (0..3).map(|c| u32::from(a[c].abs_diff(b[c]))).sum();
        assert!(d < 45, "pixel ({x}, {y}): render {a:?}, real {b:?}");
    }
}

#[test]
fn a_grey_clip_keeps_a_grey_keyframe() {
    let dir = workdir("grey");
    let stream = dir.join("call.salam");
    let tracks = sample().join("fcp_gt.json");
    salam(&["encode", tracks.to_str().unwrap(), "--keyframe", "--out", stream.to_str().unwrap()]);
    let (k, img) = keyframe_of(&stream);
    assert!(!img.color().has_color(), "a grey source costs no chroma: {:?}", img.color());
    assert_eq!(k.rect, [0, 0, 640, 490]);
}
