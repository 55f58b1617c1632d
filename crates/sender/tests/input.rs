//! Frame input and init files on real files: each bad input gives one line
//! naming the file.

use sender::input::FrameSource;
use sender::{TrackOptions, track_sequence};
use std::path::{Path, PathBuf};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("sender-input-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("frames")).unwrap();
    d
}

fn gray(w: u32, h: u32, v: u8) -> image::GrayImage {
    image::GrayImage::from_fn(w, h, |x, y| image::Luma([v.wrapping_add((x * 3 + y * 7) as u8)]))
}

fn err(seq: &Path) -> String {
    let opts = TrackOptions::default();
    track_sequence(seq, &opts, &mut |_, _| {}).unwrap_err().to_string()
}

#[test]
fn empty_folder_corrupt_frame_and_size_change_are_named() {
    let d = tmpdir("empty");
    let e = err(&d);
    assert!(e.contains("frames") && e.contains("no frames"), "{e}");

    let d = tmpdir("corrupt");
    gray(32, 24, 10).save(d.join("frames/000001.png")).unwrap();
    std::fs::write(d.join("frames/000002.png"), b"\x89PNG\r\n\x1a\nnot really").unwrap();
    let mut src = FrameSource::open(&d).unwrap();
    assert!(src.next().unwrap().is_ok());
    let e = src.next().unwrap().unwrap_err().to_string();
    assert!(e.contains("000002.png: corrupt frame"), "{e}");
    assert_eq!(e.lines().count(), 1);

    let d = tmpdir("sizes");
    gray(32, 24, 10).save(d.join("frames/000001.png")).unwrap();
    gray(30, 24, 10).save(d.join("frames/000002.png")).unwrap();
    let e = FrameSource::open(&d).unwrap().nth(1).unwrap().unwrap_err().to_string();
    assert!(e.contains("000002.png: frame is 30x24, but the first frame is 32x24"), "{e}");
}

#[test]
fn sixteen_bit_and_colour_frames_become_luma() {
    let d = tmpdir("depth");
    let g16 =
        image::ImageBuffer::<image::Luma<u16>, _>::from_fn(8, 4, |x, _| image::Luma([(x * 8000) as u16]));
    g16.save(d.join("frames/a.png")).unwrap();
    let rgb = image::RgbImage::from_fn(8, 4, |_, _| image::Rgb([200, 200, 200]));
    rgb.save(d.join("frames/b.png")).unwrap();
    let frames: Vec<_> = FrameSource::open(&d).unwrap().map(|f| f.unwrap()).collect();
    assert!((frames[0].data[1] - 8000.0 / 257.0).abs() < 1e-3);
    assert!((frames[1].data[5] - 200.0).abs() < 0.5, "{}", frames[1].data[5]);
}

#[test]
fn y4m_file_tracks_like_the_frame_folder() {
    // The bundled sample written as a gray y4m stream must give the same tracks.
    let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let frames: Vec<_> = FrameSource::open(seq).unwrap().take(12).map(|f| f.unwrap()).collect();
    let (w, h) = (frames[0].width, frames[0].height);
    let mut y4m = format!("YUV4MPEG2 W{w} H{h} F25:1 Ip A1:1 Cmono\n").into_bytes();
    for f in &frames {
        y4m.extend_from_slice(b"FRAME\n");
        y4m.extend(f.data.iter().map(|&v| v.round() as u8));
    }
    let d = tmpdir("y4m");
    let file = d.join("clip.y4m");
    std::fs::write(&file, &y4m).unwrap();
    let opts = TrackOptions { init: Some(seq.join("fcp_init.json")), ..Default::default() };
    let a = track_sequence(&file, &opts, &mut |_, _| {}).unwrap();
    assert_eq!(a.frames.len(), 12);
    assert_eq!(a.fps, 25.0);
    let dir = d.join("dir");
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    for (k, f) in frames.iter().enumerate() {
        let img = image::GrayImage::from_fn(w as u32, h as u32, |x, y| {
            image::Luma([f.data[y as usize * w + x as usize].round() as u8])
        });
        img.save(dir.join(format!("frames/{:06}.png", k + 1))).unwrap();
    }
    let b = track_sequence(&dir, &opts, &mut |_, _| {}).unwrap();
    assert_eq!(a.frames, b.frames);
    // Without --init a stream starts from the face found on frame 1.
    let auto = track_sequence(&file, &TrackOptions::default(), &mut |_, _| {}).unwrap();
    let init = sender::init::load_init(&seq.join("fcp_init.json"), w, h).unwrap();
    let iod = fap::schema::iod(&init);
    let err: f32 =
        auto.frames[0].iter().zip(&init).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).sum::<f32>()
            / (29.0 * iod);
    assert!(err < 0.05, "automatic init {:.1} % IOD from fcp_init.json", 100.0 * err);
    // A stream without a face says so.
    let flat = d.join("flat.y4m");
    let mut y4m = format!("YUV4MPEG2 W{w} H{h} F25:1 Ip A1:1 Cmono\nFRAME\n").into_bytes();
    y4m.extend(std::iter::repeat_n(90u8, w * h));
    std::fs::write(&flat, &y4m).unwrap();
    let e = track_sequence(&flat, &TrackOptions::default(), &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("flat.y4m frame 1: no face found"), "{e}");
}

#[test]
fn bundled_sample_is_tracked_accurately() {
    let seq = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let t = track_sequence(seq, &TrackOptions::default(), &mut |_, _| {}).unwrap();
    let r = sender::eval::load_reference(seq).unwrap().unwrap();
    let s = sender::eval::score(&t.frames, &r);
    assert!(s.mean_nme < 0.5 && s.failure_frac == 0.0, "{s:?}");
    let c = t.confidence.unwrap();
    assert_eq!(c.len(), t.frames.len());
    assert!(c.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
}

/// The bundled sample: grey JPEG frames with `fcp_init.json` and ground truth.
const SAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam");

/// A colour copy of the sample whose BT.601 luma is the grey frame's: the
/// same picture a colour camera gives a tracker that weighs R, G, B as
/// BT.601 does. Skin-like chroma (Cb around −10, Cr around +16) that
/// varies across the picture as a face's does (lips redder than cheeks),
/// clamped at the ends.
fn colour_copy(dir: &Path, frames: usize, jpeg: Option<u8>) {
    std::fs::copy(format!("{SAMPLE}/fcp_init.json"), dir.join("fcp_init.json")).unwrap();
    std::fs::copy(format!("{SAMPLE}/meta.json"), dir.join("meta.json")).unwrap();
    for k in 1..=frames {
        let g = image::open(format!("{SAMPLE}/frames/{k:06}.jpg")).unwrap().to_luma8();
        let rgb = image::RgbImage::from_fn(g.width(), g.height(), |x, y| {
            let v = f32::from(g.get_pixel(x, y)[0]);
            let cb = -10.0 + 8.0 * (x as f32 / 9.0).sin();
            let cr = 16.0 + 12.0 * (y as f32 / 7.0).cos();
            let c = |f: f32| f.round().clamp(0.0, 255.0) as u8;
            image::Rgb([c(v + 1.402 * cr), c(v - 0.344_136 * cb - 0.714_136 * cr), c(v + 1.772 * cb)])
        });
        match jpeg {
            None => rgb.save(dir.join(format!("frames/{k:06}.png"))).unwrap(),
            Some(q) => {
                let f = std::fs::File::create(dir.join(format!("frames/{k:06}.jpg"))).unwrap();
                image::codecs::jpeg::JpegEncoder::new_with_quality(f, q).encode_image(&rgb).unwrap();
            }
        }
    }
}

/// Mean and largest distance between two tracks' points over every
/// frame, % IOD.
fn gaps(a: &[fap::FcpSet], b: &[fap::FcpSet]) -> (f32, f32) {
    let iod = fap::schema::iod(&a[0]);
    let (mut worst, mut sum, mut n) = (0.0f32, 0.0f32, 0.0f32);
    for (p, q) in a.iter().zip(b) {
        for (u, v) in p.iter().zip(q.iter()) {
            let d = ((u[0] - v[0]).powi(2) + (u[1] - v[1]).powi(2)).sqrt();
            worst = worst.max(d);
            sum += d;
            n += 1.0;
        }
    }
    (100.0 * sum / n / iod, 100.0 * worst / iod)
}

/// A colour camera and a grey one give the tracker the same frames: the
/// tracker reads BT.601 luma (a JPEG's own Y′ plane), so a grey clip and
/// its colour copy track within 0.05 % IOD — every point of every frame
/// for a lossless (PNG) copy, on average for a copy re-encoded as colour
/// JPEG (its Y′ is quantised again: measured 2026-12-25, mean 0.4 levels
/// off, largest single-point gap 0.22 % IOD). With the `image` crate's
/// Rec. 709 luma the copy's luma is off by a pattern of ±3 levels and the
/// tracks part (the test fails).
#[test]
fn a_grey_clip_and_its_colour_copy_track_alike() {
    let n = 40;
    let grey_dir = tmpdir("grey");
    std::fs::copy(format!("{SAMPLE}/fcp_init.json"), grey_dir.join("fcp_init.json")).unwrap();
    std::fs::copy(format!("{SAMPLE}/meta.json"), grey_dir.join("meta.json")).unwrap();
    for k in 1..=n {
        let name = format!("frames/{k:06}.jpg");
        std::fs::copy(format!("{SAMPLE}/{name}"), grey_dir.join(&name)).unwrap();
    }
    let opts = TrackOptions::default();
    let grey = track_sequence(&grey_dir, &opts, &mut |_, _| {}).unwrap().frames;
    for (tag, jpeg) in [("png", None), ("jpeg", Some(95))] {
        let d = tmpdir(&format!("colour-{tag}"));
        colour_copy(&d, n, jpeg);
        // The frames themselves: the copy's luma is the grey frame's.
        let a = FrameSource::open(&grey_dir).unwrap().next().unwrap().unwrap();
        let b = FrameSource::open(&d).unwrap().next().unwrap().unwrap();
        let diff = a.data.iter().zip(&b.data).map(|(x, y)| (x - y).abs()).sum::<f32>() / a.data.len() as f32;
        assert!(diff < 1.5, "{tag}: mean luma difference {diff} levels");
        let colour = track_sequence(&d, &opts, &mut |_, _| {}).unwrap().frames;
        let (mean, max) = gaps(&grey, &colour);
        eprintln!(
            "{tag}: luma {diff:.3} levels off; tracks {mean:.4} % IOD apart on average, {max:.4} at most"
        );
        let gap = if jpeg.is_some() { mean } else { max };
        assert!(gap <= 0.05, "{tag}: colour copy tracks {gap} % IOD from the grey clip");
    }
}

/// A JPEG cut short still decodes (the decoder fills the rest), and the
/// end-of-image check that warns about it sees the cut: the frame is kept.
#[test]
fn a_truncated_jpeg_still_decodes() {
    let d = tmpdir("cut");
    let bytes = std::fs::read(format!("{SAMPLE}/frames/000001.jpg")).unwrap();
    std::fs::write(d.join("frames/000001.jpg"), &bytes[..5000.min(bytes.len() / 2)]).unwrap();
    let f = sender::input::decode_image(&d.join("frames/000001.jpg")).unwrap();
    assert!(f.width > 0 && f.height > 0);
}
