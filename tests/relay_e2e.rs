//! The whole call through real processes and real loopback sockets:
//! `salam encode` → `salam send` → `salam serve` → two (and a late) `salam view`,
//! whose decoded.json must equal `salam decode` of the same stream.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SALAM: &str = env!("CARGO_BIN_EXE_salam");

mod common;
use common::{Proc, http_get};

fn salam(args: &[&str]) -> std::process::Output {
    let out = Command::new(SALAM).args(args).output().unwrap();
    assert!(out.status.success(), "salam {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

fn serve(secret: Option<&str>) -> (Proc, String) {
    serve_at("127.0.0.1:0", secret)
}

fn serve_at(addr: &str, secret: Option<&str>) -> (Proc, String) {
    common::serve_with(addr, secret, Stdio::null())
}

/// `room` as the relay's `/rooms` lists it, if it exists.
fn room_info(addr: &str, room: &str) -> Option<serde_json::Value> {
    let v: serde_json::Value = serde_json::from_str(&http_get(addr, "/rooms")).unwrap();
    v["rooms"].as_array().unwrap().iter().find(|r| r["name"] == room).cloned()
}

fn participants(addr: &str, room: &str) -> usize {
    room_info(addr, room).map_or(0, |r| r["participants"].as_array().unwrap().len())
}

fn wait_participants(addr: &str, room: &str, n: usize) {
    let t0 = Instant::now();
    while participants(addr, room) < n {
        assert!(t0.elapsed() < Duration::from_secs(30), "{n} participants never joined {room}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Packets the relay has received on the first stream of `room`.
fn stream_packets(addr: &str, room: &str) -> u64 {
    room_info(addr, room).and_then(|r| r["streams"].get(0).and_then(|s| s["packets"].as_u64())).unwrap_or(0)
}

fn view(addr: &str, room: &str, out: &Path, extra: &[&str]) -> Proc {
    let server = format!("ws://{addr}");
    let mut args = vec!["view", "--server", &server, "--room", room, "--duration", "120"];
    let out_s = out.to_str().unwrap();
    args.extend(["--out", out_s]);
    args.extend(extra);
    Proc(Command::new(SALAM).args(&args).stdout(Stdio::null()).stderr(Stdio::piped()).spawn().unwrap())
}

fn decoded_in(dir: &Path) -> serde_json::Value {
    let sub: Vec<PathBuf> =
        std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    assert_eq!(sub.len(), 1, "one stream folder in {}", dir.display());
    assert!(sub[0].join("frames").join("000001.png").is_file(), "rendered frames in {}", sub[0].display());
    serde_json::from_str(&std::fs::read_to_string(sub[0].join("decoded.json")).unwrap()).unwrap()
}

fn workdir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Encodes the bundled sample's ground truth into `dir/clip.salam`; returns it
/// and what `salam decode` gives for it (what every viewer must match).
fn sample_clip(dir: &Path) -> (PathBuf, serde_json::Value) {
    let sample = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam/fcp_gt.json");
    let clip = dir.join("clip.salam");
    let reference = dir.join("ref.json");
    // One frame per packet: replayed as a live call would send it.
    salam(&["encode", sample, "--frames-per-packet", "1", "--out", clip.to_str().unwrap()]);
    salam(&["decode", clip.to_str().unwrap(), "--out", reference.to_str().unwrap()]);
    let want: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&reference).unwrap()).unwrap();
    (clip, want)
}

#[test]
fn send_serve_view_matches_salam_decode_and_late_joiner_converges() {
    let dir = workdir("relay_e2e");
    let (clip, want) = sample_clip(&dir);
    let want_frames = want["frames"].as_array().unwrap().clone();

    let (mut server, addr) = serve(None);
    let mut v1 = view(&addr, "call", &dir.join("v1"), &["--stats"]);
    let mut v2 = view(&addr, "call", &dir.join("v2"), &[]);
    wait_participants(&addr, "call", 2);
    let server_url = format!("ws://{addr}");
    let mut sender = Proc(
        Command::new(SALAM)
            .args(["send", clip.to_str().unwrap(), "--server", &server_url, "--room", "call", "--realtime"])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // Join late: once the second I-frame (frame 50) and 5 packets more have gone by.
    let packets = fap::container::read(&std::fs::read(&clip).unwrap()).unwrap();
    let second_intra = packets
        .iter()
        .position(|p| matches!(p, fap::packet::Packet::Frame(f) if f.start == fap::packet::Start::Intra(50)))
        .expect("an I-frame at frame 50");
    let t0 = Instant::now();
    while stream_packets(&addr, "call") < second_intra as u64 + 6 {
        assert!(t0.elapsed() < Duration::from_secs(30), "the stream never got past frame 50");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut late = view(&addr, "call", &dir.join("late"), &[]);
    sender.wait_ok("salam send", Duration::from_secs(60));
    for (v, name) in [(&mut v1, "view 1"), (&mut v2, "view 2"), (&mut late, "late view")] {
        v.wait_ok(name, Duration::from_secs(60));
    }
    assert_eq!(decoded_in(&dir.join("v1")), want, "viewer 1 decodes exactly what salam decode does");
    assert_eq!(decoded_in(&dir.join("v2")), want, "viewer 2 decodes exactly what salam decode does");
    let late_doc = decoded_in(&dir.join("late"));
    let got = late_doc["frames"].as_array().unwrap();
    assert!(
        !got.is_empty() && got.len() < want_frames.len(),
        "the late joiner missed the start: {}",
        got.len()
    );
    let start = want_frames.len() - got.len();
    assert!(start.is_multiple_of(50), "the late joiner starts at an I-frame (frame {start})");
    assert_eq!(got.as_slice(), &want_frames[start..], "and then matches the stream exactly");

    let metrics = http_get(&addr, "/metrics");
    assert!(metrics.contains("salam_drops_total 0"), "{metrics}");
    // SIGTERM: graceful shutdown, exit 0.
    let st = Command::new("kill").args(["-TERM", &server.0.id().to_string()]).status().unwrap();
    assert!(st.success());
    server.wait_ok("salam serve after SIGTERM", Duration::from_secs(10));
}

#[test]
fn tokens_gate_the_cli() {
    let dir = workdir("relay_tokens");
    let (_server, addr) = serve(Some("e2e-secret"));
    let server_url = format!("ws://{addr}");
    let bad = Command::new(SALAM)
        .args(["view", "--server", &server_url, "--room", "r", "--token", "v1.nope.nope", "--duration", "5"])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("401") && err.contains("invalid token"), "{err}");
    let minted = Command::new(SALAM)
        .args(["token", "--room", "r", "--role", "view", "--ttl", "5m"])
        .env("SALAM_SECRET", "e2e-secret")
        .output()
        .unwrap();
    assert!(minted.status.success());
    let token = String::from_utf8(minted.stdout).unwrap().trim().to_string();
    let ok = Command::new(SALAM)
        .args(["view", "--server", &server_url, "--room", "r", "--token", &token, "--duration", "0.5"])
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let long = Command::new(SALAM)
        .args(["token", "--room", "r", "--ttl", "2d"])
        .env("SALAM_SECRET", "e2e-secret")
        .env_remove("SALAM_MAX_TOKEN_LIFETIME")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&long.stderr);
    assert!(!long.status.success() && err.contains("maximum token lifetime"), "{err}");
    // With a secret the public address keeps the room list to itself.
    assert!(http_get(&addr, "/rooms").contains("admin route"));
}

/// `salam serve ARGS --addr 127.0.0.1:0 --admin-addr 127.0.0.1:0` with a
/// secret; the public and the admin address.
fn serve_with_admin(extra: &[&str]) -> (Proc, String, String) {
    let mut child = Command::new(SALAM)
        .args(["serve", "--addr", "127.0.0.1:0", "--admin-addr", "127.0.0.1:0"])
        .args(extra)
        .env("SALAM_SECRET", "e2e-secret")
        .env_remove("SALAM_ADMIN_TOKEN")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let proc = Proc(child);
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let public = line.trim().split_once("://").unwrap().1.to_string();
    line.clear();
    out.read_line(&mut line).unwrap();
    let admin = line.trim().strip_prefix("admin on http://").unwrap().to_string();
    (proc, public, admin)
}

#[test]
fn admin_addr_serves_the_admin_routes_apart() {
    let (_proc, public, admin) = serve_with_admin(&[]);
    assert!(http_get(&public, "/rooms").contains("admin route"));
    assert!(http_get(&public, "/metrics").contains("admin route"));
    assert_eq!(http_get(&public, "/healthz"), "ok\n");
    assert_eq!(http_get(&admin, "/rooms"), r#"{"rooms":[]}"#);
    assert!(http_get(&admin, "/metrics").contains("salam_limit_hits_total"));
    // Off loopback the admin routes want a token.
    let refused = Command::new(SALAM)
        .args(["serve", "--addr", "127.0.0.1:0", "--admin-addr", "0.0.0.0:0"])
        .env("SALAM_SECRET", "e2e-secret")
        .env_remove("SALAM_ADMIN_TOKEN")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && err.contains("SALAM_ADMIN_TOKEN"), "{err}");
}

#[test]
fn sender_reconnects_after_a_relay_restart_and_resumes_at_an_i_frame() {
    let dir = workdir("relay_reconnect");
    let (clip, want) = sample_clip(&dir);
    let want_frames = want["frames"].as_array().unwrap().clone();

    let (first, addr) = serve(None);
    let server_url = format!("ws://{addr}");
    let mut sender = Proc(
        Command::new(SALAM)
            .args(["send", clip.to_str().unwrap(), "--server", &server_url, "--room", "re", "--realtime"])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    wait_participants(&addr, "re", 1);
    std::thread::sleep(Duration::from_millis(600));
    drop(first);
    let (_second, addr2) = serve_at(&addr, None);
    assert_eq!(addr2, addr);
    let mut v = view(&addr, "re", &dir.join("v"), &[]);
    sender.wait_ok("salam send across a relay restart", Duration::from_secs(60));
    v.wait_ok("salam view on the restarted relay", Duration::from_secs(60));
    let got = decoded_in(&dir.join("v"));
    let got = got["frames"].as_array().unwrap();
    assert!(!got.is_empty() && got.len() < want_frames.len(), "{} frames after the restart", got.len());
    let start = want_frames.len() - got.len();
    assert!(start.is_multiple_of(50), "resumed at an I-frame (frame {start})");
    assert_eq!(got.as_slice(), &want_frames[start..]);
}

#[test]
fn send_checks_its_input_before_connecting() {
    // Nothing listens on port 1: a sender that connected first would report
    // the connection after its retries instead of the missing input.
    for input in ["/nonexistent/clip", "/nonexistent/clip.y4m", "/nonexistent/clip.salam"] {
        let out = Command::new(SALAM)
            .args([
                "send",
                input,
                "--server",
                "ws://127.0.0.1:1",
                "--room",
                "r",
                "--init",
                "/nonexistent/i.json",
            ])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{input}");
        assert!(
            err.contains(input) && !err.contains("attempts") && err.lines().count() == 1,
            "{input}: {err}"
        );
    }
}

/// Mints a token for `room` with the e2e secret.
fn token(room: &str, role: &str) -> String {
    let out = Command::new(SALAM)
        .args(["token", "--room", room, "--role", role, "--ttl", "10m"])
        .env("SALAM_SECRET", "e2e-secret")
        .output()
        .unwrap();
    assert!(out.status.success());
    String::from_utf8(out.stdout).unwrap().trim().to_string()
}

#[test]
fn send_and_view_over_wss_with_a_self_made_certificate() {
    let dir = workdir("relay_wss");
    let (clip, want) = sample_clip(&dir);
    let ck = rcgen::generate_simple_self_signed(vec!["localhost".to_string()]).unwrap();
    let (cert, key) = (dir.join("cert.pem"), dir.join("key.pem"));
    std::fs::write(&cert, ck.cert.pem()).unwrap();
    std::fs::write(&key, ck.signing_key.serialize_pem()).unwrap();
    let (cert_s, key_s) = (cert.to_str().unwrap(), key.to_str().unwrap());
    let (_server, addr, admin) = serve_with_admin(&["--tls-cert", cert_s, "--tls-key", key_s]);
    let port = addr.rsplit_once(':').unwrap().1;
    let url = format!("wss://localhost:{port}");
    let out = dir.join("v");
    let view_token = token("tls", "view");
    let mut v = Proc(
        Command::new(SALAM)
            .args(["view", "--server", &url, "--room", "tls", "--ca", cert_s, "--token", &view_token])
            .args(["--duration", "120", "--out", out.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    wait_participants(&admin, "tls", 1);
    let send_token = token("tls", "publish");
    let mut sender = Proc(
        Command::new(SALAM)
            .args(["send", clip.to_str().unwrap(), "--server", &url, "--room", "tls", "--ca", cert_s])
            .args(["--token", &send_token])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    sender.wait_ok("salam send over wss://", Duration::from_secs(60));
    v.wait_ok("salam view over wss://", Duration::from_secs(60));
    assert_eq!(decoded_in(&out), want, "the viewer over TLS decodes exactly what salam decode does");
    // Without --ca the self-signed relay is refused, in one line.
    let refused = Command::new(SALAM)
        .args(["view", "--server", &url, "--room", "tls", "--token", &view_token, "--duration", "1"])
        .arg("--out")
        .arg(dir.join("refused"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && err.lines().count() == 1, "{err}");
}
