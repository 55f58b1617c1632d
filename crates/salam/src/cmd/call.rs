//! `salam call`: join a room with your face and voice, and get the page that
//! shows everyone else's. The camera and the microphone come from ffmpeg
//! (V4L2, ALSA, PulseAudio) or, for tests and demos, from a sequence folder
//! and a WAV file; tracking starts automatically and restarts when the face
//! is lost (`live`); Ctrl-C ends the stream so the others see it end.

use super::live::{self, Mic};
use anyhow::{Context, bail};
use client::publish::Publisher;
use fap::packet::Packet;
use server::token::Role;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;
use tokio::sync::mpsc;

/// Arguments of `salam call`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    room: super::room::RoomArgs,
    /// The camera: a V4L2 device (/dev/video0, read through ffmpeg), a
    /// sequence (frame folder or .y4m, played at its frame rate), or - for
    /// y4m on stdin.
    #[arg(long, default_value = "/dev/video0")]
    camera: PathBuf,
    /// The microphone: alsa:DEVICE or pulse:DEVICE (through ffmpeg), a mono
    /// 16 kHz WAV or a .salam stream's voice (sample 0 with the first frame), or none. Default: the
    /// sequence's audio.wav (or voice.salam) when it has one, none for stdin, else alsa:default.
    #[arg(long)]
    mic: Option<String>,
    /// Camera frame size asked of a V4L2 device.
    #[arg(long, default_value = "640x480")]
    video_size: String,
    /// Frame rate asked of a V4L2 device (and of a sequence without one of its own).
    #[arg(long, default_value_t = 25.0)]
    fps: f64,
    /// Which face the automatic start takes when the frame has several (1 = leftmost).
    #[arg(long)]
    face: Option<usize>,
    /// Initial FCPs instead of the automatic start.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Batch frames (and the voice with them) into one message for up to this many ms.
    #[arg(long, default_value_t = 100.0)]
    max_delay: f64,
    /// Frames of look-ahead for the encoder (default: as many as fit in 100 ms).
    #[arg(long)]
    latency_frames: Option<usize>,
    /// Opus rate of the voice, kbit/s.
    #[arg(long, default_value_t = f64::from(voice::DEFAULT_BITRATE) / 1000.0)]
    opus_kbps: f64,
    /// Also write every packet sent as a .salam file (what the others decoded).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Open the page with this program (e.g. xdg-open or chromium) besides printing it.
    #[arg(long)]
    browser: Option<String>,
    /// After a lost connection, give up after this many failed attempts in a row.
    #[arg(long, default_value_t = 8)]
    retries: u32,
}

/// ffmpeg processes that stop with the call (dropped: killed and reaped).
struct Children(Vec<Child>);

impl Drop for Children {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn ffmpeg(args: &[&str]) -> anyhow::Result<Child> {
    Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-nostdin"])
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .context("starting ffmpeg (apt-get install ffmpeg)")
}

fn is_device(p: &Path) -> bool {
    p.starts_with("/dev")
}

/// The page of `room` on the relay: http(s) for ws(s), with the caller's own
/// stream hidden (`me`) and the token in the fragment, never in the path.
pub fn page_url(server: &str, room: &str, me: &str, token: Option<&str>) -> anyhow::Result<String> {
    let base = if let Some(h) = server.strip_prefix("ws://") {
        format!("http://{h}")
    } else if let Some(h) = server.strip_prefix("wss://") {
        format!("https://{h}")
    } else {
        bail!("{server}: the relay address must start with ws:// or wss://");
    };
    let enc = |s: &str| -> String {
        s.bytes()
            .map(|b| {
                if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) {
                    (b as char).to_string()
                } else {
                    format!("%{b:02X}")
                }
            })
            .collect()
    };
    let mut url = format!("{}/room/{room}#me={}", base.trim_end_matches('/'), enc(me));
    if let Some(t) = token {
        url.push_str(&format!("&token={}", enc(t)));
    }
    Ok(url)
}

/// A name that two calls of one user do not share (each page hides the
/// stream named like its own call).
fn default_name() -> String {
    let user = std::env::var("USER").ok().filter(|u| !u.is_empty()).unwrap_or_else(|| "guest".into());
    format!("{user}-{:04x}", std::process::id() & 0xffff)
}

/// The microphone as `Mic`, and the ffmpeg process behind a live one.
fn open_mic(spec: Option<&str>, camera: &Path, children: &mut Children) -> anyhow::Result<Mic> {
    let default;
    let spec = match spec {
        Some(s) => s,
        None if camera.is_dir()
            && [camera.join("audio.wav"), camera.join(super::encode::VOICE_FILE)]
                .iter()
                .any(|p| p.is_file()) =>
        {
            let wav = camera.join("audio.wav");
            default = if wav.is_file() { wav } else { camera.join(super::encode::VOICE_FILE) }
                .display()
                .to_string();
            &default
        }
        None if camera.as_os_str() == "-" || !is_device(camera) => "none",
        None => "alsa:default",
    };
    if spec == "none" {
        return Ok(Mic::None);
    }
    let (format, device) = match spec.split_once(':') {
        Some((f @ ("alsa" | "pulse"), d)) => (f, d),
        _ => {
            let pcm = super::encode::voice_pcm(Path::new(spec)).with_context(|| format!("--mic {spec}"))?;
            return Ok(Mic::Wav(pcm));
        }
    };
    let rate = voice::SAMPLE_RATE.to_string();
    let mut child = ffmpeg(&["-f", format, "-i", device, "-ac", "1", "-ar", &rate, "-f", "s16le", "-"])?;
    let mut out = child.stdout.take().context("ffmpeg gave no output pipe")?;
    children.0.push(child);
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        // 20 ms chunks: the frame loop takes whatever has come in.
        let mut buf = vec![0u8; voice::SAMPLE_RATE as usize / 50 * 2];
        loop {
            match out.read_exact(&mut buf) {
                Ok(()) => {
                    let pcm = buf.chunks_exact(2).map(|b| i16::from_le_bytes([b[0], b[1]])).collect();
                    if tx.send(pcm).is_err() {
                        return;
                    }
                }
                Err(e) => {
                    tracing::warn!("microphone: {e}");
                    return;
                }
            }
        }
    });
    Ok(Mic::Live(rx))
}

/// The camera as frames, and the ffmpeg process behind a device.
fn open_camera(args: &CallInput, children: &mut Children) -> anyhow::Result<sender::input::FrameSource> {
    if !is_device(&args.camera) {
        return Ok(sender::input::FrameSource::open(&args.camera)?);
    }
    let fps = args.fps.to_string();
    let dev = args.camera.to_string_lossy();
    let mut child = ffmpeg(&[
        "-f",
        "v4l2",
        "-framerate",
        &fps,
        "-video_size",
        &args.video_size,
        "-i",
        &dev,
        "-f",
        "yuv4mpegpipe",
        "-pix_fmt",
        "yuv420p",
        "-",
    ])?;
    let out = child.stdout.take().context("ffmpeg gave no output pipe")?;
    children.0.push(child);
    Ok(sender::input::FrameSource::from_y4m(Box::new(std::io::BufReader::new(out)), args.camera.clone())?)
}

/// What the capture thread needs of the arguments.
struct CallInput {
    camera: PathBuf,
    mic: Option<String>,
    video_size: String,
    fps: f64,
    face: Option<usize>,
    init: Option<PathBuf>,
    max_delay: f64,
    latency_frames: Option<usize>,
    bitrate: i32,
    record: bool,
}

/// The capture thread: opens the camera and the microphone, finds the face,
/// says `ready`, then runs the live loop; the recording when asked.
fn produce(
    args: &CallInput,
    tx: &mpsc::Sender<Packet>,
    keyframe: &AtomicBool,
    stop: &AtomicBool,
    ready: std::sync::mpsc::SyncSender<()>,
) -> anyhow::Result<Option<Vec<u8>>> {
    let mut children = Children(Vec::new());
    let mut src = open_camera(args, &mut children)?;
    let mic = open_mic(args.mic.as_deref(), &args.camera, &mut children)?;
    let first = src.next().with_context(|| format!("{}: no frames", args.camera.display()))??;
    let init = args.init.clone().unwrap_or_else(|| PathBuf::from(sender::AUTO_INIT));
    let init = sender::initial_points(&args.camera, Some(&init), args.face, &first)
        .with_context(|| format!("{}: frame 1", args.camera.display()))?;
    let _ = ready.send(());
    // A sequence's own rate (y4m header, meta.json), else as asked.
    let fps = src.fps().filter(|f| f.is_finite() && *f > 0.0).unwrap_or(args.fps);
    let opts = live::Opts {
        // A sequence plays at its frame rate, as a camera would give it; a
        // camera is never ahead of it. Frames are dated by their capture.
        realtime: true,
        max_rate: fps,
        fps,
        face: args.face,
        latency_frames: args.latency_frames,
        max_delay: args.max_delay,
        bitrate: args.bitrate,
        keyframe_kbps: live::KEYFRAME_KBPS,
    };
    let mut sink = live::Sink { tx, record: args.record.then(Vec::new) };
    live::run(src, first, init, &opts, mic, &mut sink, keyframe, stop)?;
    Ok(sink.record)
}

/// Runs `salam call`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.max_delay >= 0.0 && args.max_delay.is_finite(), "--max-delay must be ≥ 0 ms");
    anyhow::ensure!(args.fps > 0.0 && args.fps.is_finite(), "--fps must be positive");
    let name = args.room.name.clone().unwrap_or_else(default_name);
    let mut target = args.room.target(Role::Publish);
    target.name = Some(name.clone());
    target.url()?;
    let page = page_url(&target.server, &target.room, &name, target.token.as_deref())?;
    let kf_args = CallInput {
        camera: args.camera.clone(),
        mic: args.mic.clone(),
        video_size: args.video_size.clone(),
        fps: args.fps,
        face: args.face,
        init: args.init.clone(),
        max_delay: args.max_delay,
        latency_frames: args.latency_frames,
        bitrate: (args.opus_kbps * 1000.0).round().clamp(500.0, 512_000.0) as i32,
        record: args.record.is_some(),
    };
    let (server, room) = (target.server.clone(), target.room.clone());
    let publisher =
        Publisher::new(target, args.retries).with_max_delay(Duration::from_secs_f64(args.max_delay / 1000.0));
    let kf = publisher.keyframe();
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = mpsc::channel::<Packet>(64);
    // Camera, microphone and the face are checked before connecting: a
    // missing device is one line at once.
    let (ready_tx, ready) = std::sync::mpsc::sync_channel::<()>(1);
    let producer = {
        let stop = stop.clone();
        std::thread::spawn(move || produce(&kf_args, &tx, &kf, &stop, ready_tx))
    };
    if ready.recv().is_err() {
        producer.join().map_err(|_| anyhow::anyhow!("the tracking thread panicked"))??;
        bail!("the camera ended before its first frame");
    }
    println!("page {page}");
    eprintln!("joining room {room} as {name:?}; the others are on {page} (Ctrl-C leaves)");
    if let Some(b) = &args.browser
        && let Err(e) = Command::new(b).arg(&page).stdout(Stdio::null()).stderr(Stdio::null()).spawn()
    {
        tracing::warn!("{b}: cannot open the page: {e}");
    }
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let sent = rt.block_on(async {
        let stop = stop.clone();
        // Ctrl-C ends the stream: the loop sends its end, the publisher flushes and closes.
        tokio::spawn(async move {
            if tokio::signal::ctrl_c().await.is_ok() {
                stop.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        });
        super::send::publish(&publisher, rx, &server, &room).await
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let produced = producer.join().map_err(|_| anyhow::anyhow!("the tracking thread panicked"))?;
    let stats = sent?;
    let recorded = produced?;
    if let (Some(path), Some(bytes)) = (&args.record, recorded) {
        live::write_record(path, bytes)?;
    }
    eprintln!(
        "left room {room}: sent {} packets ({} bytes, {} messages) in {:.1} s, {} reconnects",
        stats.packets,
        stats.bytes,
        stats.messages,
        stats.elapsed.as_secs_f64(),
        stats.reconnects
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::page_url;

    #[test]
    fn the_page_is_the_relays_room_with_the_caller_hidden() {
        assert_eq!(
            page_url("ws://127.0.0.1:8080", "R", "ali b", None).unwrap(),
            "http://127.0.0.1:8080/room/R#me=ali%20b"
        );
        assert_eq!(
            page_url("wss://relay.example/", "R", "x", Some("t.k")).unwrap(),
            "https://relay.example/room/R#me=x&token=t.k"
        );
        assert!(page_url("http://x", "R", "x", None).is_err());
    }
}
