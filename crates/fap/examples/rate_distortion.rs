//! Rate–distortion table of the codec on the shared clips (synth: exact
//! `fcp_gt.json`; real: dlib `landmarks_ref.json` through the fcp29 schema).
//!
//! `cargo run --release -p fap --example rate_distortion -- [--live] [DATA_DIR] [Q...]`
//! (the file encoder with whole-clip look-ahead, or `--live`: frame by frame)
//! (DATA_DIR defaults to `../shared/data` beside the repo; Q to 16 24 32 40 48).
//! Columns: payload kbit/s at the clip's fps, coding error (decoded vs input
//! FCPs, % IOD) over the 13 tracked points (mean, max) and over all 29.

use fap::clip::{Planner, encode_clip};
use fap::codec::{Params, coding_error, decode_packets};
use fap::schema::{FcpSet, Schema};
use std::path::{Path, PathBuf};

fn load(dir: &Path) -> Option<(Vec<FcpSet>, f64)> {
    let meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("meta.json")).ok()?).ok()?;
    let fps = meta.get("fps").and_then(|v| v.as_f64()).unwrap_or(25.0);
    if let Ok(t) = std::fs::read_to_string(dir.join("fcp_gt.json")) {
        return Some((fap::Tracks::from_json(&t).ok()?.frames, fps));
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("landmarks_ref.json")).ok()?).ok()?;
    let mut out: Vec<FcpSet> = vec![];
    for f in v.get("frames")?.as_array()? {
        let pts: Option<Vec<[f32; 2]>> = serde_json::from_value(f.clone()).ok();
        match pts.and_then(|p| <[[f32; 2]; 68]>::try_from(p).ok()) {
            Some(lm) => out.push(Schema::get().from_ibug68(&lm)),
            None => out.push(*out.last()?),
        }
    }
    Some((out, fps))
}

/// (payload kbit/s, tracked mean, tracked max, all mean, all max).
pub fn measure(frames: &[FcpSet], fps: f64, params: Params, lookahead: bool) -> [f64; 5] {
    let (pk, st) = encode_clip(
        &params,
        frames,
        None,
        fps,
        (0, 0),
        None,
        if lookahead { Planner::File } else { Planner::live(fps) },
    );
    let (_, dec) = decode_packets(&pk).expect("own stream decodes");
    let dec: Vec<FcpSet> = dec.iter().map(|d| d.fcps).collect();
    let [tmean, tmax, amean, amax] = coding_error(frames, &dec);
    [st.payload_bytes as f64 * 8.0 / (frames.len() as f64 / fps) / 1000.0, tmean, tmax, amean, amax]
}

fn main() {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let live = args.iter().any(|a| a == "--live");
    args.retain(|a| a != "--live");
    let data = if args.first().is_some_and(|a| Path::new(a).is_dir()) {
        PathBuf::from(args.remove(0))
    } else {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"))
    };
    let qs: Vec<u16> = if args.is_empty() {
        vec![16, 24, 32, 40, 48]
    } else {
        args.iter().filter_map(|a| a.parse().ok()).collect()
    };
    println!(
        "{:<32} {:>4} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "clip", "q", "pay_kbps", "trk_mean", "trk_max", "all_mean", "all_max"
    );
    for set in ["synth", "real"] {
        let Ok(rd) = std::fs::read_dir(data.join(set)) else { continue };
        let mut dirs: Vec<PathBuf> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        dirs.sort();
        for d in dirs {
            let Some((frames, fps)) = load(&d) else { continue };
            for &q in &qs {
                // SALAM_HOLD / SALAM_SMOOTHING override the encoder-side knobs (experiments).
                let env = |k: &str, d: f32| std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(d);
                let p = Params::default();
                let params = Params {
                    qscale: q,
                    hold: env("SALAM_HOLD", p.hold),
                    smoothing: env("SALAM_SMOOTHING", p.smoothing),
                    ..p
                };
                let m = measure(&frames, fps, params, !live);
                let name = d.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
                println!(
                    "{:<32} {:>4} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
                    name, q, m[0], m[1], m[2], m[3], m[4]
                );
            }
        }
    }
}
