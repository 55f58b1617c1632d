//! The numbers on the shared clips and the bundled sample, at
//! default settings, on the references as input (synth: exact
//! `fcp_gt.json`; real: dlib, through the fcp29 schema), measured on what
//! the decoder makes of the bytes:
//! * the live encoder (`salam send`: default look-ahead, no clip-wide
//!   search, so nothing here holds by construction): payload ≤ 1.0 kbit/s,
//!   coding error (13 tracked points) mean ≤ 1 % and max ≤ 3 % of the IOD;
//! * the file encoder (`salam encode`): the whole `.salam` file without
//!   keyframe ≤ 1.2 kbit/s, max error ≤ 3 % (its mean is what its λ search
//!   aims at, 0.95 %, so only the decoder-side equality is checked, in
//!   `fap::lookahead`'s tests).
//!
//! Needs `../shared/data`; skipped with a message if absent, failed under CI.

use fap::clip::{Planner, encode_clip};
use fap::codec::{Params, coding_error, decode_packets};
use fap::schema::{FcpSet, Schema};
use std::path::{Path, PathBuf};
#[path = "../../../tests/common/shared.rs"]
mod shared;

fn shared() -> Option<PathBuf> {
    shared::shared_root(&["data"]).map(|r| r.join("data"))
}

fn load(dir: &Path) -> (Vec<FcpSet>, f64) {
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).unwrap()).unwrap();
    let fps = meta["fps"].as_f64().unwrap();
    if let Ok(t) = std::fs::read_to_string(dir.join("fcp_gt.json")) {
        return (fap::Tracks::from_json(&t).unwrap().frames, fps);
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("landmarks_ref.json")).unwrap()).unwrap();
    let mut out: Vec<FcpSet> = vec![];
    for f in v["frames"].as_array().unwrap() {
        let pts: Vec<[f32; 2]> = serde_json::from_value(f.clone()).unwrap();
        out.push(Schema::get().from_ibug68(&pts.try_into().unwrap()));
    }
    (out, fps)
}

fn clips() -> Vec<PathBuf> {
    let Some(data) = shared() else { return vec![] };
    let mut dirs: Vec<PathBuf> = ["synth", "real"]
        .iter()
        .flat_map(|set| std::fs::read_dir(data.join(set)).unwrap().map(|e| e.unwrap().path()))
        .filter(|p| p.join("meta.json").exists())
        .collect();
    dirs.sort();
    assert!(dirs.len() >= 10, "{} clips", dirs.len());
    dirs.push(PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam")));
    dirs
}

fn kbps(bytes: usize, frames: usize, fps: f64) -> f64 {
    bytes as f64 * 8.0 / (frames as f64 / fps) / 1000.0
}

#[test]
fn live_encoder_meets_the_targets_on_every_clip() {
    for d in clips() {
        let (frames, fps) = load(&d);
        let (pk, st) = encode_clip(&Params::default(), &frames, None, fps, (0, 0), None, Planner::live(fps));
        let rate = kbps(st.payload_bytes as usize, frames.len(), fps);
        let dec: Vec<FcpSet> = decode_packets(&pk).unwrap().1.iter().map(|d| d.fcps).collect();
        assert_eq!(dec.len(), frames.len());
        let [mean, max, _, _] = coding_error(&frames, &dec);
        eprintln!("{} (live): {rate:.3} kbit/s, error mean {mean:.3} max {max:.3} % IOD", d.display());
        assert!(rate <= 1.0, "{}: {rate} kbit/s", d.display());
        assert!(mean <= 1.0 && max <= 3.0, "{}: error mean {mean} max {max}", d.display());
    }
}

#[test]
fn file_encoder_whole_file_fits_and_no_frame_strays() {
    for d in clips() {
        let (frames, fps) = load(&d);
        let params = Params { frames_per_packet: fap::packet::MAX_FRAMES, ..Params::default() };
        let (pk, _) = encode_clip(&params, &frames, None, fps, (0, 0), None, Planner::File);
        let file = fap::container::write(&pk);
        let rate = kbps(file.len(), frames.len(), fps);
        let back = fap::container::read(&file).unwrap();
        let dec: Vec<FcpSet> = decode_packets(&back).unwrap().1.iter().map(|d| d.fcps).collect();
        assert_eq!(dec.len(), frames.len());
        let [mean, max, _, _] = coding_error(&frames, &dec);
        eprintln!(
            "{} (file): whole file {rate:.3} kbit/s, error mean {mean:.3} max {max:.3} % IOD",
            d.display()
        );
        assert!(rate <= 1.2, "{}: whole file {rate} kbit/s", d.display());
        assert!(max <= 3.0, "{}: error max {max}", d.display());
    }
}
