//! `salam eval` as a user runs it, on a data folder in the `../shared/data`
//! layout built from the bundled sample: one good clip with ground truth,
//! one whose `meta.json` marks the brows unreliable, one without a
//! reference, and one with a corrupt frame. The broken one must be named
//! with its error in both report files and on stderr, the others measured,
//! the exit status non-zero; every key report.json has must be documented
//! in proto/REPORT.md.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

const FRAMES: usize = 12;

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample/speech_salam")
}

/// A copy of the sample's first frames, its init and (optionally) its ground truth.
fn clip(dir: &Path, gt: bool, meta: Option<&str>) {
    fs::create_dir_all(dir.join("frames")).unwrap();
    for k in 1..=FRAMES {
        let f = format!("frames/{k:06}.jpg");
        fs::copy(sample().join(&f), dir.join(&f)).unwrap();
    }
    fs::copy(sample().join("fcp_init.json"), dir.join("fcp_init.json")).unwrap();
    if gt {
        fs::copy(sample().join("fcp_gt.json"), dir.join("fcp_gt.json")).unwrap();
    }
    if let Some(m) = meta {
        fs::write(dir.join("meta.json"), m).unwrap();
    }
}

/// Every key path of `v`: objects as `a.b`, lists of objects as `a[]`.
fn paths(v: &serde_json::Value, prefix: &str, out: &mut BTreeSet<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let p = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                out.insert(p.clone());
                paths(x, &p, out);
            }
        }
        serde_json::Value::Array(a) if a.iter().any(|x| x.is_object()) => {
            for x in a {
                paths(x, &format!("{prefix}[]"), out);
            }
        }
        _ => {}
    }
}

/// Whether documented `pattern` (`*` = one or more path segments) names `path`.
fn matches(pattern: &str, path: &str) -> bool {
    match pattern.split_once('*') {
        None => pattern == path,
        Some((head, tail)) => {
            let Some(rest) = path.strip_prefix(head) else { return false };
            (1..=rest.len()).any(|i| rest.is_char_boundary(i) && matches(tail, &rest[i..]))
        }
    }
}

#[test]
fn a_broken_sequence_is_reported_and_the_rest_measured() {
    let root = std::env::temp_dir().join(format!("salam-eval-test-{}", std::process::id()));
    let _ = fs::remove_dir_all(&root);
    let data = root.join("data");
    clip(&data.join("synth/good"), true, None);
    clip(
        &data.join("synth/unreliable_brows"),
        true,
        Some(r#"{"fps": 25, "reference_unreliable": {"points": [10, 11, 28, 29], "why": "test"}}"#),
    );
    clip(&data.join("real/no_reference"), false, None);
    clip(&data.join("synth/broken"), true, None);
    fs::write(data.join("synth/broken/frames/000005.jpg"), b"not a jpeg").unwrap();
    let out = root.join("report");
    let run = Command::new(env!("CARGO_BIN_EXE_salam"))
        .args(["eval"])
        .arg(&data)
        .arg("--report")
        .arg(&out)
        .args(["--frames", &FRAMES.to_string(), "--qscale", "32,96", "--crf", "30,45", "--scale", "1,0.5"])
        .args(["--max-delay", "0,200"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&run.stderr);
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(!run.status.success(), "eval must fail when a sequence does:\n{stdout}\n{stderr}");
    let last = stderr.lines().last().unwrap_or("");
    assert!(last.starts_with("salam: 1 of 4 sequences failed: broken"), "{stderr}");

    let report: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let seqs = report["sequences"].as_array().unwrap();
    let names: Vec<&str> = seqs.iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["no_reference", "broken", "good", "unreliable_brows"]);
    assert_eq!(report["failed"], serde_json::json!(["broken"]));
    let broken = &seqs[1];
    let err = broken["error"].as_str().unwrap();
    assert!(err.contains("000005.jpg"), "the error names the bad frame: {err}");
    assert!(broken["result"].is_null());
    for s in [&seqs[0], &seqs[2], &seqs[3]] {
        assert!(s["error"].is_null(), "{s}");
        let r = &s["result"];
        assert_eq!(r["frames"], FRAMES);
        assert!(r["coding"]["live"]["payload_kbps"].as_f64().unwrap() > 0.0);
        assert_eq!(r["coding"]["live"]["bits_per_frame"].as_array().unwrap().len(), FRAMES);
        assert_eq!(r["rd"]["qscale"].as_array().unwrap().len(), 2);
        assert_eq!(r["rd"]["max_delay"].as_array().unwrap().len(), 2);
        let ssim = r["rendering"]["ssim"].as_f64().unwrap();
        assert!(ssim > 0.5 && ssim <= 1.0, "texture-mode SSIM {ssim}");
        assert!(out.join(r["strip_png"].as_str().unwrap()).is_file());
        if report["settings"]["h264"]["available"] == true {
            assert_eq!(r["h264"]["runs"].as_array().unwrap().len(), 4);
            assert!(r["h264"]["vs_payload"]["ratio"].as_f64().unwrap() > 1.0, "{}", r["h264"]);
        } else {
            assert!(r["h264"].is_null());
        }
    }
    if report["settings"]["h264"]["available"] != true {
        // Said in both files.
        assert!(report["settings"]["h264"]["note"].as_str().unwrap().contains("ffmpeg"));
        assert!(stdout.contains("H.264 baseline not run"));
        assert!(std::env::var_os("CI").is_none(), "CI installs ffmpeg: the baseline must run there");
    }
    // Ground truth scored; brows left out where meta.json says so; no reference, no score.
    let good = &seqs[2]["result"]["tracking"];
    assert!(good["default"]["nme"].as_f64().unwrap() < 2.0);
    assert!(good["default"]["regions"]["brows"].is_number());
    assert_eq!(good["default"]["per_frame"].as_array().unwrap().len(), FRAMES);
    let unreliable = &seqs[3]["result"];
    assert_eq!(unreliable["unscored_points"], serde_json::json!([10, 11, 28, 29]));
    assert!(unreliable["tracking"]["default"]["regions"]["brows"].is_null());
    assert!(unreliable["tracking"]["paper"]["regions"]["mouth"].is_number());
    assert!(seqs[0]["result"]["tracking"]["default"].is_null());
    assert_eq!(report["overall"]["measured"], 3);
    assert_eq!(report["overall"]["failed"], 1);

    let html = fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("Failed sequences") && html.contains("000005.jpg"), "the page names the failure");
    assert!(html.matches("<svg").count() >= 3 * 3, "plots per measured sequence");
    assert!(html.contains("data:image/png;base64,"), "strips are embedded");
    assert!(!html.contains("src=\"strips/"), "self-contained");

    // Every key written is documented.
    let doc =
        fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../../proto/REPORT.md")).unwrap();
    let documented: Vec<&str> = doc
        .lines()
        .filter_map(|l| l.strip_prefix("| `"))
        .filter_map(|l| l.split_once('`').map(|(k, _)| k))
        .collect();
    let mut keys = BTreeSet::new();
    paths(&report, "", &mut keys);
    let missing: Vec<&String> = keys.iter().filter(|k| !documented.iter().any(|d| matches(d, k))).collect();
    assert!(missing.is_empty(), "keys missing from proto/REPORT.md: {missing:?}");
    fs::remove_dir_all(&root).unwrap();
}

#[test]
fn documented_patterns_match_as_meant() {
    assert!(matches("overall.*.ssim", "overall.all.ssim"));
    assert!(matches("overall.*.ssim", "overall.by_kind[].summary.ssim"));
    assert!(!matches("overall.*.ssim", "overall.ssim"));
    assert!(matches("a.b", "a.b") && !matches("a.b", "a.bc"));
}
