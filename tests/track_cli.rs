//! `salam track --params`: a key the tracker does not know fails the run
//! with one line naming it, before any frame is read.

use std::path::Path;
use std::process::Command;

const SALAM: &str = env!("CARGO_BIN_EXE_salam");

#[test]
fn a_misspelt_params_key_is_a_one_line_error_naming_it() {
    let seq = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample/speech_salam");
    let out = std::env::temp_dir().join(format!("salam-track-cli-{}.json", std::process::id()));
    let o = Command::new(SALAM)
        .args(["track", seq.to_str().unwrap(), "--out", out.to_str().unwrap(), "--no-score"])
        .args(["--params", r#"{"bogus":1}"#])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("--params") && err.contains("unknown field `bogus`"), "{err}");
    assert!(!out.exists(), "nothing is written");
}
