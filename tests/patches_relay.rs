//! Appearance patches through a real relay (`salam serve`): a viewer who
//! joins after the patches went by still gets the whole bank, after the
//! header and the keyframe and before its first frame packet, one patch per
//! slot as the stream last set it; and a live send of a sequence (`salam
//! send` tracking it, the loop `salam call` shares) chooses and sends
//! patches itself, within `salam encode --patches`'s budget.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const SALAM: &str = env!("CARGO_BIN_EXE_salam");

mod common;
use common::Proc;

fn workdir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("patches_relay").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_late_joiner_gets_the_patch_bank_from_the_relay() {
    let dir = workdir("late");
    let clip = dir.join("p.salam");
    let sample = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample/speech_salam");
    // A low threshold: the synthetic sample is near its keyframe everywhere.
    let o = Command::new(SALAM)
        .args([
            "encode",
            sample.to_str().unwrap(),
            "--out",
            clip.to_str().unwrap(),
            "--keyframe",
            "--patches",
        ])
        .args(["--patch-threshold", "2", "--frames-per-packet", "1", "--no-audio"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut bank = BTreeMap::new();
    for p in fap::container::read(&std::fs::read(&clip).unwrap()).unwrap() {
        if let fap::packet::Packet::Patch(x) = p {
            bank.insert(x.slot, x);
        }
    }
    assert!(!bank.is_empty(), "the clip has patches");
    let (_relay, addr) = common::serve_with("127.0.0.1:0", None, Stdio::null());
    let _send = Proc(
        Command::new(SALAM)
            .args(["send", clip.to_str().unwrap(), "--server", &format!("ws://{addr}"), "--room", "bank"])
            .args(["--loop", "--max-rate", "100"])
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // One lap (90 frames at 100 fps) has gone by: every patch was published.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let target = client::Target {
        server: format!("ws://{addr}"),
        room: "bank".into(),
        token: None,
        role: Some(server::token::Role::View),
        name: Some("late".into()),
        ca: None,
    };
    let (mut ws, _) = client::join(&target, 20).await.unwrap();
    let (mut order, mut got) = (String::new(), BTreeMap::new());
    let t0 = Instant::now();
    while !order.contains('F') {
        assert!(t0.elapsed() < Duration::from_secs(20), "no frame packet: {order}");
        let Some(client::Event::Packet { packet, .. }) =
            client::next_event(&mut ws, Duration::from_secs(10)).await.unwrap()
        else {
            continue;
        };
        order.push(match packet {
            fap::packet::Packet::Header(_) => 'H',
            fap::packet::Packet::Keyframe(_) => 'K',
            fap::packet::Packet::Patch(x) => {
                got.insert(x.slot, x);
                'P'
            }
            fap::packet::Packet::Frame(_) => 'F',
            _ => '.',
        });
    }
    let pictures = order.trim_end_matches('F');
    assert!(pictures.starts_with("HK"), "{order}");
    assert!(pictures.trim_start_matches(['H', 'K']).chars().all(|c| c == 'P'), "{order}");
    assert_eq!(got, bank, "the bank as the stream last set it, one patch per slot");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_live_send_of_a_sequence_sends_patches_to_a_viewer() {
    let seq = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real/lp_d14");
    if !seq.exists() {
        assert!(std::env::var_os("CI").is_none(), "{} is missing", seq.display());
        eprintln!("skipped: {} is missing", seq.display());
        return;
    }
    let (_relay, addr) = common::serve_with("127.0.0.1:0", None, Stdio::null());
    let target = client::Target {
        server: format!("ws://{addr}"),
        room: "live".into(),
        token: None,
        role: Some(server::token::Role::View),
        name: Some("viewer".into()),
        ca: None,
    };
    let (mut ws, _) = client::join(&target, 20).await.unwrap();
    let _send = Proc(
        Command::new(SALAM)
            .args(["send", seq.to_str().unwrap(), "--server", &format!("ws://{addr}"), "--room", "live"])
            .args(["--no-audio", "--max-rate", "100"])
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let (mut patches, mut bytes, mut keyframe, mut fps) = (vec![], 0usize, false, 25.0);
    let t0 = Instant::now();
    let frames = loop {
        assert!(t0.elapsed() < Duration::from_secs(240), "no end of stream: {} patches", patches.len());
        let Some(client::Event::Packet { packet, .. }) =
            client::next_event(&mut ws, Duration::from_secs(60)).await.unwrap()
        else {
            continue;
        };
        match packet {
            fap::packet::Packet::Header(h) => fps = f64::from(h.fps),
            fap::packet::Packet::Keyframe(_) => keyframe = true,
            fap::packet::Packet::Patch(x) => {
                bytes += fap::packet::Packet::Patch(x.clone()).encode().len();
                patches.push(x);
            }
            fap::packet::Packet::End { frames: n, .. } => break n,
            _ => {}
        }
    };
    assert!(keyframe, "the live stream carries a keyframe");
    assert!(!patches.is_empty(), "no patch in {frames} frames");
    assert!(patches.iter().all(|p| p.pixels().is_ok()), "every patch decodes");
    let p = sender::patches::Params::default();
    let secs = f64::from(frames) / fps;
    assert!(bytes as f64 <= p.burst_bytes + p.bytes_per_s * secs, "{bytes} B of patches in {secs} s");
    eprintln!("live send: {} patches, {bytes} B over {frames} frames", patches.len());
}
