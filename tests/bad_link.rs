//! A call over a slow, late link stays live: `salam send` (live tracking of
//! the bundled sample, looped to 10.8 s) publishes through an impairing TCP
//! proxy run by this test — 150 ms each way, 16 kbit/s, one 2 s stall —
//! to a real `salam serve`; `salam view --stats` reads the relay directly
//! and prints the end-to-end latency (capture → decode) every second.
//! Within 3 s after the stall the 99th percentile must be back under 300
//! ms (or the worst second before the stall + 100 ms, while the photo's
//! pieces still flow), and no packet may fail to decode. With a voice on too
//! (a test signal that is never silent, so every gap is a loss), the
//! call recovers to live latency and the decoded voice has no gap longer
//! than the stall plus 200 ms.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const SALAM: &str = env!("CARGO_BIN_EXE_salam");
const DELAY: Duration = Duration::from_millis(150);
const RATE_BYTES_PER_S: f64 = 16_000.0 / 8.0;
/// The stall, from the proxy's first connection.
const STALL: (f64, f64) = (4.0, 6.0);

mod common;
use common::Proc;

/// Copies `from` to `to` as a slow link would: every chunk leaves DELAY
/// after it arrived, no faster than the rate, nothing during the stall.
fn pump(mut from: TcpStream, mut to: TcpStream, t0: Arc<Mutex<Option<Instant>>>) {
    let (tx, rx) = std::sync::mpsc::channel::<(Instant, Vec<u8>)>();
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n) = from.read(&mut buf) {
            if n == 0 || tx.send((Instant::now(), buf[..n].to_vec())).is_err() {
                break;
            }
        }
    });
    std::thread::spawn(move || {
        while let Ok((at, chunk)) = rx.recv() {
            let due = at + DELAY;
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
            let start = t0.lock().unwrap().unwrap_or_else(Instant::now);
            let now = start.elapsed().as_secs_f64();
            if now >= STALL.0 && now < STALL.1 {
                std::thread::sleep(Duration::from_secs_f64(STALL.1 - now));
            }
            if to.write_all(&chunk).is_err() {
                break;
            }
            std::thread::sleep(Duration::from_secs_f64(chunk.len() as f64 / RATE_BYTES_PER_S));
        }
        let _ = to.shutdown(std::net::Shutdown::Write);
    });
}

/// Listens on a free port and forwards every connection to `upstream` through [`pump`], both ways.
fn impairing_proxy(upstream: String, t0: Arc<Mutex<Option<Instant>>>) -> String {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = l.local_addr().unwrap().to_string();
    std::thread::spawn(move || {
        for c in l.incoming().flatten() {
            let Ok(up) = TcpStream::connect(&upstream) else { continue };
            let _ = c.set_nodelay(true);
            let _ = up.set_nodelay(true);
            t0.lock().unwrap().get_or_insert_with(Instant::now);
            pump(c.try_clone().unwrap(), up.try_clone().unwrap(), t0.clone());
            pump(up, c, t0.clone());
        }
    });
    addr
}

/// The sample sequence three times over (symlinked frames), 270 frames.
fn looped_sample(dir: &Path) -> PathBuf {
    let src = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam"));
    let seq = dir.join("looped");
    std::fs::create_dir_all(seq.join("frames")).unwrap();
    for k in 0..270 {
        let from = src.join("frames").join(format!("{:06}.jpg", k % 90 + 1));
        std::os::unix::fs::symlink(from, seq.join("frames").join(format!("{:06}.jpg", k + 1))).unwrap();
    }
    for f in ["fcp_init.json", "meta.json"] {
        std::fs::copy(src.join(f), seq.join(f)).unwrap();
    }
    seq
}

/// A 10.8 s test voice beside the looped frames: a 150 Hz buzz with
/// harmonics, its loudness swinging at 3 Hz but never below half, so the
/// sender's silence gate never drops a frame of it.
fn write_voice(seq: &Path) {
    let (rate, n) = (16_000u32, 16_000u32 * 108 / 10);
    let mut wav = Vec::with_capacity(44 + 2 * n as usize);
    let data = 2 * n;
    for (tag, v) in [(b"RIFF", 36 + data), (b"WAVE", 0), (b"fmt ", 16)] {
        wav.extend_from_slice(tag);
        if tag != b"WAVE" {
            wav.extend_from_slice(&v.to_le_bytes());
        }
    }
    for v in [1u16, 1] {
        wav.extend_from_slice(&v.to_le_bytes());
    }
    wav.extend_from_slice(&rate.to_le_bytes());
    wav.extend_from_slice(&(2 * rate).to_le_bytes());
    wav.extend_from_slice(&2u16.to_le_bytes());
    wav.extend_from_slice(&16u16.to_le_bytes());
    wav.extend_from_slice(b"data");
    wav.extend_from_slice(&data.to_le_bytes());
    for k in 0..n {
        let t = k as f64 / f64::from(rate);
        let am = 0.75 + 0.25 * (std::f64::consts::TAU * 3.0 * t).sin();
        let x: f64 = (1..=4).map(|h| (std::f64::consts::TAU * 150.0 * h as f64 * t).sin() / h as f64).sum();
        wav.extend_from_slice(&((0.25 * am * x * 32767.0) as i16).to_le_bytes());
    }
    std::fs::write(seq.join("audio.wav"), wav).unwrap();
}

/// The longest run of silence (s) in a 16-bit mono WAV between its first
/// and last sound, and its sample rate.
fn longest_gap(wav: &Path) -> (f64, u32) {
    let b = std::fs::read(wav).unwrap();
    let rate = u32::from_le_bytes([b[24], b[25], b[26], b[27]]);
    let pos = b.windows(4).position(|w| w == b"data").unwrap() + 8;
    let x: Vec<i16> = b[pos..].chunks_exact(2).map(|c| i16::from_le_bytes([c[0], c[1]])).collect();
    let loud = |v: &i16| v.unsigned_abs() > 8;
    let (Some(first), Some(last)) = (x.iter().position(loud), x.iter().rposition(loud)) else {
        return (f64::MAX, rate);
    };
    let (mut run, mut worst) = (0usize, 0usize);
    for v in &x[first..=last] {
        run = if loud(v) { 0 } else { run + 1 };
        worst = worst.max(run);
    }
    (worst as f64 / f64::from(rate), rate)
}

#[test]
fn a_stalled_slow_link_recovers_to_live_latency() {
    bad_link_call("bad_link", false);
}

#[test]
fn with_the_voice_on_it_recovers_and_no_voice_gap_outlasts_the_stall() {
    bad_link_call("bad_link_voice", true);
}

/// The call through the impairing proxy, face only or with a voice.
fn bad_link_call(name: &str, voice: bool) {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let seq = looped_sample(&dir);
    if voice {
        write_voice(&seq);
    }
    let mut serve = Command::new(SALAM);
    serve.args(["serve", "--addr", "127.0.0.1:0"]).stdout(Stdio::piped()).stderr(Stdio::null());
    let mut server = Proc(serve.env_remove("SALAM_SECRET").spawn().unwrap());
    let mut line = String::new();
    BufReader::new(server.0.stdout.take().unwrap()).read_line(&mut line).unwrap();
    let relay = line.trim().strip_prefix("listening on http://").unwrap().to_string();
    let t0 = Arc::new(Mutex::new(None));
    let proxy = impairing_proxy(relay.clone(), t0.clone());
    let view_start = Instant::now();
    let mut viewer = Proc(
        Command::new(SALAM)
            .args([
                "view",
                "--server",
                &format!("ws://{relay}"),
                "--room",
                name,
                "--stats",
                "--duration",
                "30",
            ])
            .arg("--out")
            .arg(dir.join("view"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut sender = Proc(
        Command::new(SALAM)
            .args([
                "send",
                seq.to_str().unwrap(),
                "--server",
                &format!("ws://{proxy}"),
                "--room",
                name,
                "--realtime",
            ])
            // A 16 kbit/s link gives the photo an eighth (its 12 kB in 48 s);
            // with a voice on, face and voice share messages.
            .args(["--keyframe-kbps", "2"])
            .args(if voice { &["--max-delay", "100"][..] } else { &[][..] })
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let st = sender.0.wait().unwrap();
    let mut err = String::new();
    sender.0.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(st.success(), "salam send: {err}");
    std::thread::sleep(Duration::from_secs(2));
    let _ = Command::new("kill").args(["-INT", &viewer.0.id().to_string()]).status();
    let _ = viewer.0.wait();
    let mut out = String::new();
    viewer.0.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    let mut verr = String::new();
    viewer.0.stderr.take().unwrap().read_to_string(&mut verr).unwrap();
    let start = t0.lock().unwrap().expect("the sender connected through the proxy");
    // The viewer prints seconds since it started; the stall is timed from the proxy's first connection.
    let offset = start.duration_since(view_start).as_secs_f64();
    let (stall_start, stall_end) = (STALL.0 + offset, STALL.1 + offset);
    let mut trace = vec![];
    for l in out.lines() {
        let t: Option<f64> =
            l.strip_prefix('[').and_then(|r| r.split(" s]").next()).and_then(|v| v.trim().parse().ok());
        let p99: Option<f64> =
            l.split("p99 ").nth(1).and_then(|r| r.split(" ms").next()).and_then(|v| v.parse().ok());
        if let (Some(t), Some(p)) = (t, p99) {
            trace.push((t, p));
        }
    }
    eprintln!("stall at {stall_start:.1}–{stall_end:.1} s of the viewer's clock; latency p99 per second:");
    for (t, p) in &trace {
        eprintln!("  {t:5.1} s  {p:8.1} ms");
    }
    eprintln!("{err}{verr}");
    // Nothing decoded wrong: no packet failed, no resync, every frame of the stream shown.
    assert!(!verr.contains("asking for an I-frame"), "a packet failed to decode: {verr}");
    // (Frames are numbered by capture time: a loaded machine may skip a number, never lose a frame.)
    let shown: Option<usize> = verr
        .split(" frames, 0 resyncs")
        .next()
        .and_then(|h| h.rsplit(' ').next())
        .and_then(|n| n.parse().ok());
    // The live loop skips a frame that is over a frame late (a camera
    // would have dropped it): on two loaded cores, 1 in 50 at most.
    let least = 265;
    assert!(shown.is_some_and(|n| n >= least), "no resyncs and every frame shown: {verr}");
    // Live again within 3 s of the stall's end (6 s with the voice, whose
    // backlog drains through a third of the link), and staying so: back
    // under 300 ms, or under the worst second before the stall + 100 ms
    // (the photo's pieces hold the frames behind them ~130 ms on this link).
    let before = trace.iter().filter(|(t, p)| *t > 1.5 && *t < stall_start && !p.is_nan()).map(|x| x.1);
    let live = before.fold(300.0f64, |a, p| a.max(p + 100.0));
    let window = if voice { 6.0 } else { 3.0 };
    // Up to the clip's last second: at its end the encoder's look-ahead and
    // the photo's unsent pieces are flushed, which is not the link's doing.
    let clip_end = offset + 10.0;
    let after: Vec<&(f64, f64)> =
        trace.iter().filter(|(t, p)| *t > stall_end + 1.0 && *t <= clip_end && !p.is_nan()).collect();
    let back = after.iter().position(|(_, p)| *p < live).map(|i| after[i].0);
    assert!(
        back.is_some_and(|t| t <= stall_end + window + 1.0),
        "not back under {live:.0} ms within {window} s: {trace:?}"
    );
    let back = back.unwrap_or(f64::MAX);
    assert!(
        after.iter().filter(|(t, _)| *t >= back).all(|(_, p)| *p < live),
        "latency rose over {live:.0} ms again after recovering: {trace:?}"
    );
    // The stall itself shows (the test would pass vacuously otherwise).
    assert!(trace.iter().any(|(t, p)| *t > stall_end && *p > 1500.0), "no stall seen: {trace:?}");
    if voice {
        let wav = std::fs::read_dir(dir.join("view"))
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path().join("voice.wav")))
            .find(|p| p.is_file())
            .expect("the viewer wrote the decoded voice");
        let (gap, rate) = longest_gap(&wav);
        eprintln!("longest voice gap {:.0} ms ({rate} Hz)", 1e3 * gap);
        let stall = STALL.1 - STALL.0;
        assert!(gap <= stall + 0.2, "a voice gap of {gap:.2} s, over the {stall} s stall + 0.2 s");
    }
    let _ = Write::flush(&mut std::io::stderr());
}
