//! The voice through real processes: `salam encode` (st_aoc with its
//! audio.wav) → `salam send --realtime --max-delay 100` → `salam serve` →
//! `salam view --out` (and a late joiner), whose voice.wav must be the
//! samples `salam decode --voice` gives for the same file, and whose face
//! must still be exactly `salam decode`'s.
//!
//! Needs `../shared/data/real/st_aoc` (a speech clip with audio.wav): skipped
//! with a reason without it, a failure when `CI` is set.

mod common;

use common::{Proc, http_get, serve_with};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SALAM: &str = env!("CARGO_BIN_EXE_salam");

fn salam(args: &[&str]) -> std::process::Output {
    let out = Command::new(SALAM).args(args).output().unwrap();
    assert!(out.status.success(), "salam {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

fn serve() -> (Proc, String) {
    serve_with("127.0.0.1:0", None, Stdio::null())
}

fn room(addr: &str, room: &str) -> Option<serde_json::Value> {
    let v: serde_json::Value = serde_json::from_str(&http_get(addr, "/rooms")).unwrap();
    v["rooms"].as_array().unwrap().iter().find(|r| r["name"] == room).cloned()
}

fn wait_until(what: &str, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < Duration::from_secs(30), "{what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn view(addr: &str, out: &Path) -> Proc {
    let server = format!("ws://{addr}");
    Proc(
        Command::new(SALAM)
            .args(["view", "--server", &server, "--room", "voice", "--duration", "120", "--out"])
            .arg(out)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    )
}

fn stream_dir(dir: &Path) -> PathBuf {
    let sub: Vec<PathBuf> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    assert_eq!(sub.len(), 1, "one stream folder in {}", dir.display());
    sub[0].clone()
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn the_voice_goes_through_the_relay_sample_exact_and_a_late_joiner_hears_from_the_next_packet() {
    let clip = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real/st_aoc");
    if !clip.join("audio.wav").is_file() {
        assert!(std::env::var_os("CI").is_none(), "{}: missing, and CI is set", clip.display());
        eprintln!("skipped: {} has no audio.wav (../shared is missing)", clip.display());
        return;
    }
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("voice_e2e");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (file, reference, ref_wav) = (dir.join("clip.salam"), dir.join("ref.json"), dir.join("ref.wav"));
    let s = |p: &Path| p.to_str().unwrap().to_string();
    // audio.wav beside landmarks_ref.json is taken by default.
    let out = salam(&[
        "encode",
        &s(&clip.join("landmarks_ref.json")),
        "--frames-per-packet",
        "1",
        "--json",
        "--out",
        &s(&file),
    ]);
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let sent_audio = report["audio"]["packets"].as_u64().unwrap();
    // 8 s of speech = 134 frames of 60 ms; its pauses are not sent.
    assert!((60..134).contains(&sent_audio), "{sent_audio} audio packets");
    assert!(report["audio"]["opus_payload_kbps"].as_f64().unwrap() < 10.0, "{}", report["audio"]);
    salam(&["decode", &s(&file), "--out", &s(&reference), "--voice", &s(&ref_wav)]);
    let want_voice = voice::read_wav(&ref_wav).unwrap();
    // The natively decoded voice is the clip's own sound (Opus at 8 kbit/s: not
    // waveform-exact, but the same loudness while speaking).
    let source = voice::read_wav(&clip.join("audio.wav")).unwrap();
    let rms =
        |x: &[i16]| (x.iter().map(|&v| f64::from(v).powi(2)).sum::<f64>() / x.len().max(1) as f64).sqrt();
    let (a, b) = (rms(&source[..want_voice.len().min(source.len())]), rms(&want_voice));
    assert!(b > 0.5 * a && b < 1.5 * a, "decoded voice RMS {b:.0} vs source {a:.0}");

    let (_server, addr) = serve();
    let mut v1 = view(&addr, &dir.join("v1"));
    wait_until("the viewer never joined", || room(&addr, "voice").is_some());
    let server_url = format!("ws://{addr}");
    let mut sender = Proc(
        Command::new(SALAM)
            .args([
                "send",
                &s(&file),
                "--server",
                &server_url,
                "--room",
                "voice",
                "--realtime",
                "--max-delay",
                "100",
            ])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // A late joiner, 3 s in.
    let t0 = Instant::now();
    wait_until("the stream never started", || {
        room(&addr, "voice").is_some_and(|r| r["streams"].as_array().is_some_and(|v| !v.is_empty()))
    });
    std::thread::sleep(Duration::from_secs(3).saturating_sub(t0.elapsed()));
    let mut late = view(&addr, &dir.join("late"));
    let sent = sender.wait_ok("salam send", Duration::from_secs(60));
    v1.wait_ok("view", Duration::from_secs(60));
    late.wait_ok("late view", Duration::from_secs(60));

    // Face and voice shared messages: fewer messages than packets.
    let nums: Vec<u64> = sent
        .split(|c: char| !c.is_ascii_digit())
        .filter(|w| !w.is_empty())
        .take(3)
        .map(|w| w.parse().unwrap())
        .collect();
    let (packets, messages) = (nums[0], nums[2]);
    assert!(messages < packets, "{sent}");

    let d1 = stream_dir(&dir.join("v1"));
    assert_eq!(json(&d1.join("decoded.json")), json(&reference), "the face is exactly salam decode's");
    let got = voice::read_wav(&d1.join("voice.wav")).unwrap();
    assert_eq!(got.len(), want_voice.len(), "the voice track ends where the file's does");
    let snr = voice::snr_db(&want_voice, &got);
    assert!(snr >= 40.0, "relayed voice vs salam decode --voice: SNR {snr:.1} dB");
    eprintln!("relayed voice vs native decode: SNR {snr} dB over {} samples", got.len());

    // The late joiner: silence until it joined, then the voice from the next
    // packet on; once the decoder has settled, the same samples.
    let dl = stream_dir(&dir.join("late"));
    let late_voice = voice::read_wav(&dl.join("voice.wav")).unwrap();
    let first = late_voice.iter().position(|&v| v != 0).expect("the late joiner hears something");
    assert!(first > 2 * 16_000, "it joined about 3 s in, heard from sample {first}");
    let settled = (first + 16_000).min(late_voice.len());
    let snr_late = voice::snr_db(&want_voice[settled..late_voice.len()], &late_voice[settled..]);
    assert!(snr_late >= 40.0, "late joiner, 1 s after its first packet: SNR {snr_late:.1} dB");
    eprintln!("late joiner from sample {first}: SNR {snr_late} dB after 1 s");
    let metrics = http_get(&addr, "/metrics");
    assert!(metrics.contains("salam_drops_total 0"), "nothing dropped: {metrics}");
}
