//! The numbers on the shared clips, at default settings, on the
//! references as input (synth: exact `fcp_gt.json`; real: dlib, through the
//! fcp29 schema): coding error (decoded vs input FCPs over the 13 tracked
//! points) mean ≤ 1 % and max ≤ 3 % of the inter-ocular distance on all 10
//! clips, with both encoders. The file encoder (whole-clip look-ahead, what
//! `salam encode` runs) keeps the payload ≤ 1.0 kbit/s on every clip; the
//! live encoder (frame by frame, what `salam send` runs) cannot tell jitter
//! from motion and is held to 0.4 (synth) and 1.35 kbit/s (real), what it
//! meets today.
//! Needs `../shared/data`; skipped with a message if absent, failed under CI.

use fap::clip::encode_clip;
use fap::codec::{Params, coding_error, decode_packets};
use fap::schema::{FcpSet, Schema};
use std::path::{Path, PathBuf};
fn shared() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"));
    if p.is_dir() {
        return Some(p);
    }
    assert!(std::env::var_os("CI").is_none(), "CI: {} is missing", p.display());
    eprintln!("skipped: {} not found", p.display());
    None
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

#[test]
fn default_settings_meet_the_bounds_on_every_clip() {
    let Some(data) = shared() else { return };
    let mut seen = 0;
    for set in ["synth", "real"] {
        let mut dirs: Vec<PathBuf> = std::fs::read_dir(data.join(set))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.join("meta.json").exists())
            .collect();
        dirs.sort();
        for d in dirs {
            let (frames, fps) = load(&d);
            for lookahead in [true, false] {
                let (pk, st) = encode_clip(&Params::default(), &frames, None, fps, (0, 0), None, lookahead);
                let kbps = st.payload_bytes as f64 * 8.0 / (frames.len() as f64 / fps) / 1000.0;
                let dec: Vec<FcpSet> = decode_packets(&pk).unwrap().1.iter().map(|d| d.fcps).collect();
                let [mean, max, _, _] = coding_error(&frames, &dec);
                let name = format!("{} ({})", d.display(), if lookahead { "file" } else { "live" });
                eprintln!("{name}: {kbps:.3} kbit/s, error mean {mean:.3} max {max:.3} % IOD");
                assert!(mean <= 1.0 && max <= 3.0, "{name}: error mean {mean} max {max}");
                let cap = match (lookahead, set) {
                    (true, _) => 1.0,
                    (false, "synth") => 0.4,
                    (false, _) => 1.35,
                };
                assert!(kbps <= cap, "{name}: {kbps} kbit/s");
            }
            seen += 1;
        }
    }
    assert_eq!(seen, 10);
}
