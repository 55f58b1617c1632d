//! `salam init` from the command line: a written face.json that loads as an
//! init file, and one-line errors with a non-zero exit for a frame with no
//! face or with two faces and no `--face N` (which `--face 2` resolves).

use std::path::{Path, PathBuf};
use std::process::Command;

const SALAM: &str = env!("CARGO_BIN_EXE_salam");

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample/speech_salam")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("salam-init-cli-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn init(args: &[&str]) -> (bool, String) {
    let o = Command::new(SALAM).arg("init").args(args).output().unwrap();
    (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
}

#[test]
fn init_writes_points_and_names_what_is_wrong() {
    let out = tmp("face.json");
    let (ok, err) = init(&[sample().to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(ok, "{err}");
    let p = sender::init::load_init(&out, 640, 490).unwrap();
    let want = sender::init::load_init(&sample().join("fcp_init.json"), 640, 490).unwrap();
    let iod = fap::schema::iod(&want);
    assert!(
        (p[21][0] - want[21][0]).hypot(p[21][1] - want[21][1]) < 0.1 * iod,
        "nose tip {:?} vs {:?}",
        p[21],
        want[21]
    );

    // Two copies of the frame side by side.
    let f = image::open(sample().join("frames/000001.jpg")).unwrap().to_luma8();
    let (w, h) = f.dimensions();
    let two = image::GrayImage::from_fn(2 * w, h, |x, y| *f.get_pixel(x % w, y));
    let two_path = tmp("two.png");
    two.save(&two_path).unwrap();
    let (ok, err) = init(&[two_path.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!ok);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("2 faces found; pick one with --face N"), "{err}");
    let (ok, err) = init(&[two_path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--face", "2"]);
    assert!(ok, "{err}");
    let right = sender::init::load_init(&out, 2 * w as usize, h as usize).unwrap();
    assert!(right.iter().all(|q| q[0] > w as f32), "--face 2 is the right-hand face");
    let (ok, err) = init(&[two_path.to_str().unwrap(), "--out", out.to_str().unwrap(), "--face", "3"]);
    assert!(!ok && err.contains("--face 3: only 2 face(s) found"), "{err}");

    let flat_path = tmp("flat.png");
    image::GrayImage::from_pixel(320, 240, image::Luma([100])).save(&flat_path).unwrap();
    let (ok, err) = init(&[flat_path.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.starts_with("salam: ") && err.contains("no face found"), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
}
