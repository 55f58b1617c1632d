//! Lip sync after coding (issue 31): on every real clip with speech (by its
//! meta.json), `salam bench lipsync` must find the peak of the mouth-opening
//! × voice-energy cross-correlation at the same lag, within one frame, on
//! the decoded stream as on the source. The whole call (tracking, live
//! coding, relay, page) is measured the same way in web/test/call.test.js.
//!
//! Needs `../shared/data/real`: skipped with a reason without it, a failure
//! when `CI` is set.

use std::path::Path;
use std::process::Command;

#[test]
fn coding_keeps_the_lips_on_the_voice_within_a_frame() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    if !data.join("real").is_dir() {
        assert!(std::env::var_os("CI").is_none(), "{}: missing, and CI is set", data.display());
        eprintln!("skipped: {} is missing (../shared)", data.display());
        return;
    }
    let out = Command::new(env!("CARGO_BIN_EXE_salam"))
        .args(["bench", "lipsync", "--json"])
        .arg(&data)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let clips = v["clips"].as_array().unwrap();
    assert!(!clips.is_empty(), "no clip with speech in {}", data.display());
    for c in clips {
        let (s, d) = (c["source_lag_frames"].as_i64().unwrap(), c["decoded_lag_frames"].as_i64().unwrap());
        eprintln!(
            "{}: source lag {s}, decoded {d} frames (r {} / {})",
            c["clip"], c["source_r"], c["decoded_r"]
        );
        assert!((s - d).abs() <= 1, "{c}");
        assert!(c["decoded_r"].as_f64().unwrap() > 0.1, "no correlation to speak of: {c}");
    }
}
