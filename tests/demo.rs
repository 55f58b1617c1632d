//! `salam demo` as a new user runs it, from the repository root with no
//! flags but `--out`: the whole call on the bundled sample, through a real
//! relay, must finish on its own with status 0 and write its page
//! (`demo --serve`, which then keeps running, is web/test/demo_serve.test.js),
//! with the sample's voice.

use std::process::Command;

#[test]
fn demo_finishes_with_status_0() {
    let out = std::env::temp_dir().join(format!("salam-demo-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(env!("CARGO_BIN_EXE_salam"))
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
        .args(["demo", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(run.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&run.stderr));
    assert!(stdout.contains("is identical to the local decode"), "{stdout}");
    // The sample's voice (data/sample/speech_salam/voice.salam) went through the relay too.
    assert!(stdout.contains("the viewer's voice.wav has the same samples as the local decode"), "{stdout}");
    assert!(out.join("index.html").is_file() && out.join("texture/render.gif").is_file());
    std::fs::remove_dir_all(&out).unwrap();
}
