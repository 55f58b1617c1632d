//! The rough edges a new user meets (issue 32 item 7, and the live photo of
//! issue 29), each through the real `salam` binary: y4m on a pipe, a cut-off
//! or interrupted input, the frame size carried from tracks to pixels, a frame
//! folder without a rate, plain logs in a pipe, addresses and room names in
//! errors, host names and short secrets for `serve`, `render --side-by-side`
//! on a y4m, the command order in `--help`, one-line usage errors, a live
//! `send` that carries the keyframe to `view --out`, and a `--loop` replay
//! that sends its header and keyframe once.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const SALAM: &str = env!("CARGO_BIN_EXE_salam");

fn sample() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/sample/speech_salam")
}

fn init() -> String {
    sample().join("fcp_init.json").display().to_string()
}

fn workdir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("cli_edges").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn salam(args: &[&str]) -> Output {
    Command::new(SALAM).args(args).env_remove("SALAM_LOG").output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

mod common;
use common::{Proc, http};

/// The first `n` frames of the sample as a mono y4m, padded to `w`×`h`
/// (the face keeps its coordinates), so the size is not the 640×490 a
/// renderer would guess.
fn sample_y4m(n: usize, w: u32, h: u32) -> Vec<u8> {
    let mut out = format!("YUV4MPEG2 W{w} H{h} F25:1 Ip A1:1 Cmono\n").into_bytes();
    for k in 1..=n {
        let f = image::open(sample().join(format!("frames/{k:06}.jpg"))).unwrap().to_luma8();
        out.extend_from_slice(b"FRAME\n");
        for y in 0..h {
            for x in 0..w {
                out.push(if x < f.width() && y < f.height() { f.get_pixel(x, y)[0] } else { 40 });
            }
        }
    }
    out
}

fn tracks(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn encode_reads_a_y4m_pipe_once_and_takes_init() {
    let dir = workdir("encode_pipe");
    let y4m = dir.join("cam.y4m");
    std::fs::write(&y4m, sample_y4m(12, 640, 490)).unwrap();
    let out = dir.join("x.salam");
    let o = Command::new(SALAM)
        .args(["encode", "-", "--out", out.to_str().unwrap(), "--init", &init(), "--keyframe", "--json"])
        .stdin(std::fs::File::open(&y4m).unwrap())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["frames"], 12);
    assert!(report["keyframe_bytes"].as_u64().unwrap() > 1000, "the keyframe from frame 1 of the pipe");
    let packets = fap::container::read(&std::fs::read(&out).unwrap()).unwrap();
    assert!(fap::packet::keyframe(&packets).is_some());
}

#[test]
fn a_cut_y4m_keeps_its_whole_frames_and_the_size_reaches_render() {
    let dir = workdir("cut");
    let mut bytes = sample_y4m(12, 700, 520);
    bytes.truncate(bytes.len() - 1000); // inside frame 12
    let cut = dir.join("cut.y4m");
    std::fs::write(&cut, &bytes).unwrap();
    let t = dir.join("t.json");
    let o = salam(&["track", cut.to_str().unwrap(), "--init", &init(), "--out", t.to_str().unwrap()]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("ends inside frame 12"), "{err}");
    let v = tracks(&t);
    assert_eq!(v["frames"].as_array().unwrap().len(), 11);
    assert_eq!((v["width"].as_u64(), v["height"].as_u64()), (Some(700), Some(520)));

    // No meta.json beside t.json: the size comes from the tracks file alone.
    let s = dir.join("t.salam");
    let o = salam(&["encode", t.to_str().unwrap(), "--out", s.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let (h, _) =
        fap::codec::decode_packets(&fap::container::read(&std::fs::read(&s).unwrap()).unwrap()).unwrap();
    assert_eq!((h.width, h.height), (700, 520));
    let r = dir.join("r");
    let o = salam(&["render", s.to_str().unwrap(), "--out", r.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let png = image::open(r.join("000001.png")).unwrap();
    assert_eq!((png.width(), png.height()), (700, 520));

    // --side-by-side takes the y4m itself, like every other command.
    let sbs = dir.join("sbs");
    let o = salam(&[
        "render",
        t.to_str().unwrap(),
        "--out",
        sbs.to_str().unwrap(),
        "--side-by-side",
        cut.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let png = image::open(sbs.join("000011.png")).unwrap();
    assert_eq!((png.width(), png.height()), (1400, 520));
}

#[test]
fn ctrl_c_on_a_camera_pipe_writes_what_was_tracked() {
    let dir = workdir("ctrl_c");
    let t = dir.join("t.json");
    let mut child = Proc(
        Command::new(SALAM)
            .args(["track", "-", "--init", &init(), "--out", t.to_str().unwrap()])
            .stdin(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    let mut stdin = child.0.stdin.take().unwrap();
    stdin.write_all(&sample_y4m(10, 640, 490)).unwrap();
    stdin.flush().unwrap();
    // The pipe stays open, as a camera's does; then Ctrl-C reaches the
    // pipeline (salam, and ffmpeg, whose end closes the pipe).
    std::thread::sleep(Duration::from_secs(3));
    let st = Command::new("kill").args(["-INT", &child.0.id().to_string()]).status().unwrap();
    assert!(st.success());
    std::thread::sleep(Duration::from_millis(300));
    drop(stdin);
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break s;
        }
        assert!(t0.elapsed() < Duration::from_secs(30), "salam track did not stop after Ctrl-C");
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut err = String::new();
    child.0.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert_eq!(status.code(), Some(1), "a one-line error, not death by signal: {status}\n{err}");
    assert!(err.contains("interrupted after 10 frames"), "{err}");
    assert_eq!(err.lines().filter(|l| l.starts_with("salam:")).count(), 1, "{err}");
    assert_eq!(tracks(&t)["frames"].as_array().unwrap().len(), 10);
}

#[test]
fn a_frame_folder_without_a_rate_says_so_in_plain_text() {
    let dir = workdir("no_rate");
    let frames = dir.join("frames_only");
    std::fs::create_dir_all(&frames).unwrap();
    for k in 1..=4 {
        let name = format!("{k:06}.jpg");
        std::fs::copy(sample().join("frames").join(&name), frames.join(&name)).unwrap();
    }
    let t = dir.join("t.json");
    let o = salam(&["track", frames.to_str().unwrap(), "--init", &init(), "--out", t.to_str().unwrap()]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("assuming 25 fps") && err.contains("--fps"), "{err}");
    assert!(!err.contains('\x1b'), "colour codes in a pipe: {err:?}");
    let o = salam(&[
        "track",
        frames.to_str().unwrap(),
        "--init",
        &init(),
        "--fps",
        "30",
        "--out",
        t.to_str().unwrap(),
    ]);
    assert!(o.status.success() && !stderr(&o).contains("assuming"), "{}", stderr(&o));
    assert_eq!(tracks(&t)["fps"], 30.0);
}

fn closed_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

#[test]
fn a_relay_that_is_not_there_is_named_at_once() {
    let port = closed_port();
    let server = format!("ws://127.0.0.1:{port}");
    let o = salam(&["view", "--server", &server, "--room", "r"]);
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains(&format!("127.0.0.1:{port}")), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");

    let dir = workdir("no_relay");
    let clip = dir.join("c.salam");
    let gt = sample().join("fcp_gt.json");
    assert!(salam(&["encode", gt.to_str().unwrap(), "--out", clip.to_str().unwrap()]).status.success());
    let t0 = Instant::now();
    let o = salam(&["send", clip.to_str().unwrap(), "--server", &server, "--room", "r"]);
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(3), "retried for {:?} before the first contact", t0.elapsed());
    assert!(err.contains(&format!("127.0.0.1:{port}")) && err.contains("after 1 attempt:"), "{err}");
}

#[test]
fn usage_errors_are_one_line_and_the_help_hint() {
    for args in [
        &["view", "--server", "ws://127.0.0.1:1", "--room", ".."][..],
        &["send", "x.salam", "--server", "ws://127.0.0.1:1", "--room", "."],
        &["track", "--bogus"],
    ] {
        let o = salam(args);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        let lines: Vec<&str> = err.trim().lines().collect();
        assert_eq!(lines.len(), 2, "{args:?}: {err}");
        assert!(lines[0].starts_with("salam: ") && lines[1].contains("--help"), "{err}");
    }
    let err = stderr(&salam(&["view", "--server", "ws://127.0.0.1:1", "--room", ".."]));
    assert!(err.contains("not . or .."), "{err}");
}

#[test]
fn help_lists_the_commands_in_the_order_of_a_call() {
    let o = salam(&["--help"]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    let commands: Vec<&str> = text
        .lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next())
        .collect();
    assert_eq!(
        &commands[..8],
        ["init", "track", "encode", "serve", "send", "view", "call", "render"],
        "{text}"
    );
}

/// `salam serve` at `addr`, its logs readable; the process and its `HOST:PORT`.
fn serve(addr: &str, secret: Option<&str>) -> (Proc, String) {
    common::serve_with(addr, secret, Stdio::piped())
}

fn http_get(addr: &str, path: &str) -> String {
    common::http(addr, "GET", path, b"")
}

#[test]
fn serve_takes_a_host_name_warns_on_a_short_secret_and_gives_404_reasons() {
    let (mut p, addr) = serve("localhost:0", Some("short"));
    assert!(addr.starts_with("127.0.0.1:"), "{addr}");
    let empty = http_get(&addr, "/ws/");
    assert!(empty.contains("no room given"), "{empty}");
    let other = http_get(&addr, "/nope");
    assert!(other.starts_with("HTTP/1.1 404") && other.contains("/nope: not found"), "{other}");
    let _ = p.0.kill();
    let _ = p.0.wait();
    let mut err = String::new();
    p.0.stderr.take().unwrap().read_to_string(&mut err).unwrap();
    assert!(err.contains("SALAM_SECRET is 5 bytes"), "{err}");
}

/// Mean absolute luma difference of two images over `rect` (x, y, w, h).
fn mad(a: &image::GrayImage, b: &image::GrayImage, [x0, y0, w, h]: [u32; 4]) -> f64 {
    let mut sum = 0.0;
    for y in y0..y0 + h {
        for x in x0..x0 + w {
            sum += (f64::from(a.get_pixel(x, y)[0]) - f64::from(b.get_pixel(x, y)[0])).abs();
        }
    }
    sum / f64::from(w * h)
}

#[test]
fn a_live_send_carries_the_photo_to_view_out() {
    let dir = workdir("live_photo");
    let (_relay, addr) = common::serve_with("127.0.0.1:0", None, Stdio::null());
    let server = format!("ws://{addr}");
    let out = dir.join("v");
    let mut view = Proc(
        Command::new(SALAM)
            .args(["view", "--server", &server, "--room", "photo", "--duration", "120"])
            .args(["--out", out.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    std::thread::sleep(Duration::from_millis(500));
    let mut send = Proc(
        Command::new(SALAM)
            .args(["send", sample().to_str().unwrap(), "--server", &server, "--room", "photo"])
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    send.wait_ok("salam send (live)", Duration::from_secs(120));
    view.wait_ok("salam view --out", Duration::from_secs(120));
    let sub: Vec<PathBuf> =
        std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    assert_eq!(sub.len(), 1, "one stream");
    assert!(sub[0].join("keyframe.png").is_file(), "the stream carried a keyframe");
    let k = 45;
    let textured = image::open(sub[0].join(format!("frames/{k:06}.png"))).unwrap().to_luma8();
    let cartoon_dir = dir.join("cartoon");
    let decoded = sub[0].join("decoded.json");
    let o = salam(&["render", decoded.to_str().unwrap(), "--out", cartoon_dir.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let cartoon = image::open(cartoon_dir.join(format!("{k:06}.png"))).unwrap().to_luma8();
    let real = image::open(sample().join(format!("frames/{k:06}.jpg"))).unwrap().to_luma8();
    assert_eq!(textured.dimensions(), real.dimensions());
    // The face: the points' box of frame k.
    let gt = fap::Tracks::from_json(&std::fs::read_to_string(sample().join("fcp_gt.json")).unwrap()).unwrap();
    let (mut x0, mut y0, mut x1, mut y1) = (f32::MAX, f32::MAX, f32::MIN, f32::MIN);
    for p in &gt.frames[k - 1] {
        (x0, y0, x1, y1) = (x0.min(p[0]), y0.min(p[1]), x1.max(p[0]), y1.max(p[1]));
    }
    let rect = [x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32];
    let (photo, drawn) = (mad(&textured, &real, rect), mad(&cartoon, &real, rect));
    assert!(photo < 0.5 * drawn, "texture {photo:.1} vs cartoon {drawn:.1} grey levels from the real face");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_loop_replay_sends_its_header_and_keyframe_once() {
    let dir = workdir("loop");
    let clip = dir.join("k.salam");
    let o = salam(&["encode", sample().to_str().unwrap(), "--out", clip.to_str().unwrap(), "--keyframe"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let pieces = fap::container::read(&std::fs::read(&clip).unwrap())
        .unwrap()
        .iter()
        .filter(|p| matches!(p, fap::packet::Packet::Keyframe(_)))
        .count();
    assert!(pieces > 1);
    let (_relay, addr) = common::serve_with("127.0.0.1:0", None, Stdio::null());
    let target = |name: &str| client::Target {
        server: format!("ws://{addr}"),
        room: "loop".into(),
        token: None,
        role: Some(server::token::Role::View),
        name: Some(name.into()),
        ca: None,
    };
    let (mut ws, _) = client::join(&target("first"), 20).await.unwrap();
    let _send = Proc(
        Command::new(SALAM)
            .args(["send", clip.to_str().unwrap(), "--server", &format!("ws://{addr}"), "--room", "loop"])
            .args(["--loop", "--max-rate", "150"])
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    // Five laps or more of the 90-frame clip.
    let (mut headers, mut keyframes, mut follow, mut frames) =
        (0, 0, client::Follower::default(), Vec::new());
    let t0 = Instant::now();
    while frames.len() < 5 * 90 {
        assert!(t0.elapsed() < Duration::from_secs(60), "{} frames in 60 s", frames.len());
        let Some(client::Event::Packet { packet, .. }) =
            client::next_event(&mut ws, Duration::from_secs(10)).await.unwrap()
        else {
            continue;
        };
        match &packet {
            fap::packet::Packet::Header(_) => headers += 1,
            fap::packet::Packet::Keyframe(_) => keyframes += 1,
            _ => {}
        }
        frames.extend(follow.packet(packet).frames.into_iter().map(|f| f.index));
    }
    assert_eq!((headers, keyframes), (1, pieces), "the header and the keyframe once, not once a lap");
    assert_eq!(follow.resyncs(), 0);
    assert!(frames.windows(2).all(|w| w[1] == w[0] + 1), "frame numbers go on across laps");
    // A viewer who comes later gets both from the relay.
    let (mut late, _) = client::join(&target("late"), 20).await.unwrap();
    let mut asm = fap::packet::KeyframeAssembler::default();
    let mut image = None;
    let t0 = Instant::now();
    while image.is_none() && t0.elapsed() < Duration::from_secs(10) {
        if let Some(client::Event::Packet { packet: fap::packet::Packet::Keyframe(k), .. }) =
            client::next_event(&mut late, Duration::from_secs(5)).await.unwrap()
        {
            image = asm.add(&k);
        }
    }
    assert_eq!(image, fap::packet::keyframe(&fap::container::read(&std::fs::read(&clip).unwrap()).unwrap()));
}

#[test]
fn init_edit_serves_the_points_and_saves_them() {
    let dir = workdir("init_edit");
    let out = dir.join("face.json");
    let mut child = Command::new(SALAM)
        .args(["init", sample().to_str().unwrap(), "--out", out.to_str().unwrap(), "--edit"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let _p = Proc(child);
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let addr = line.split("http://").nth(1).and_then(|r| r.split('/').next()).unwrap().to_string();

    let page = http(&addr, "GET", "/", b"");
    assert!(
        page.starts_with("HTTP/1.1 200") && page.contains("no-store") && page.contains("<html"),
        "{page}"
    );
    let png = http(&addr, "GET", "/frame.png", b"");
    assert!(png.starts_with("HTTP/1.1 200") && png.contains("image/png"));
    let pts = http(&addr, "GET", "/points.json", b"");
    let v: serde_json::Value = serde_json::from_str(pts.split_once("\r\n\r\n").unwrap().1).unwrap();
    let mut points: Vec<[f64; 2]> = serde_json::from_value(v["points"].clone()).unwrap();
    assert_eq!((points.len(), v["names"].as_array().unwrap().len()), (29, 29));
    points[21][0] += 3.0;
    let body = serde_json::json!({ "points": points }).to_string();
    let saved = http(&addr, "POST", "/save", body.as_bytes());
    assert!(saved.starts_with("HTTP/1.1 200") && saved.ends_with("saved"), "{saved}");
    let back = sender::init::load_init(&out, 640, 490).unwrap();
    assert!((f64::from(back[21][0]) - points[21][0]).abs() < 1e-3);
    let bad = http(&addr, "POST", "/save", b"{\"points\":[[1,2]]}");
    assert!(bad.starts_with("HTTP/1.1 400") && bad.contains("1 points, expected 29"), "{bad}");
    let big = http(&addr, "POST", "/save", &vec![b' '; 100 * 1024]);
    assert!(big.starts_with("HTTP/1.1 413"), "{big}");
    assert!(http(&addr, "GET", "/nope", b"").starts_with("HTTP/1.1 404"));
}
