//! `salam send`: publish a stream to a relay room — tracked and encoded live
//! from a sequence (folder, .y4m or `-` for y4m on stdin), or replayed from a
//! recorded `.salam` file. Reconnecting with backoff and resuming at an I-frame
//! is `client::publish`; live input honours the relay's keyframe requests.

use anyhow::{Context, bail};
use client::publish::{PublishError, PublishStats, Publisher};
use fap::packet::Packet;
use server::token::Role;
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

use super::live::pace;

/// Arguments of `salam send`.
#[derive(clap::Args)]
pub struct Args {
    /// A recorded .salam file to replay, or a sequence (frame folder, .y4m, - for y4m on stdin) to track and encode live.
    input: PathBuf,
    #[command(flatten)]
    room: super::room::RoomArgs,
    /// Pace at the stream's frame rate (as a camera would); otherwise as fast as --max-rate allows.
    #[arg(long)]
    realtime: bool,
    /// Packets per second at most when not --realtime (the relay closes publishers above its limit).
    #[arg(long, default_value_t = 100.0)]
    max_rate: f64,
    /// Initial FCPs for live input, or `auto` to find the face (default
    /// SEQ/fcp_init.json when it exists, else `auto`).
    #[arg(long)]
    init: Option<PathBuf>,
    /// Which face `auto` takes when the frame has several (1 = leftmost).
    #[arg(long)]
    face: Option<usize>,
    /// Frame rate for live input when neither the y4m header nor meta.json gives one.
    #[arg(long)]
    fps: Option<f64>,
    /// After a lost connection, give up after this many failed attempts in a
    /// row (with backoff). The first connection is tried once: a relay that is
    /// not there is reported at once.
    #[arg(long, default_value_t = 8)]
    retries: u32,
    /// Live input: frames of look-ahead for the encoder, each adding a frame
    /// of latency (default: as many as fit in 100 ms — 3 at 30 fps, 2 at 25).
    #[arg(long)]
    latency_frames: Option<usize>,
    /// Live input: batch frames into one message for up to this many ms (0 = a message per changed frame).
    #[arg(long, default_value_t = 0.0)]
    max_delay: f64,
    /// Live input: the keyframe's pieces go out at no more than this rate (kbit/s), so the photo does not crowd a thin link.
    #[arg(long, default_value_t = super::live::KEYFRAME_KBPS)]
    keyframe_kbps: f64,
    /// Replay: start over after the last packet, until stopped (`salam demo
    /// --serve` runs this). The laps are one stream: the header and the
    /// keyframe go out once (late viewers get them from the relay), the frame
    /// numbers go on.
    #[arg(long = "loop")]
    repeat: bool,
    /// Live input: the voice to send with the face (a replayed .salam sends the voice it holds).
    #[command(flatten)]
    audio: super::encode::AudioArgs,
}

/// Frames per packet for a batching delay: the first frame of a packet
/// waits for the frames of the next `max_delay_ms`.
pub fn frames_per_packet(max_delay_ms: f64, fps: f64) -> u8 {
    let n = (max_delay_ms.max(0.0) * fps / 1000.0 + 1e-9).floor() + 1.0;
    n.clamp(1.0, f64::from(fap::packet::MAX_FRAMES)) as u8
}

/// Microseconds since the Unix epoch: the stream header's epoch is wall-clock
/// capture time so viewers can measure capture → decode latency.
pub fn now_us() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Where packets come from.
enum Source {
    /// Recorded packets; the header's epoch is restamped at send time.
    Replay(Vec<Packet>),
    /// A sequence tracked and encoded on a worker thread.
    Live,
}

fn is_salam(p: &Path) -> bool {
    p.extension().is_some_and(|e| e.eq_ignore_ascii_case("salam"))
}

/// Runs `salam send`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.max_rate > 0.0 && args.max_rate.is_finite(), "--max-rate must be positive");
    anyhow::ensure!(args.max_delay >= 0.0 && args.max_delay.is_finite(), "--max-delay must be ≥ 0 ms");
    let source = if is_salam(&args.input) {
        let bytes =
            std::fs::read(&args.input).with_context(|| format!("{}: cannot read", args.input.display()))?;
        let packets = fap::container::read(&bytes).with_context(|| format!("{}", args.input.display()))?;
        if !matches!(packets.first(), Some(Packet::Header(_))) {
            bail!("{}: does not start with a stream header", args.input.display());
        }
        Source::Replay(packets)
    } else {
        Source::Live
    };
    let target = args.room.target(Role::Publish);
    target.url()?;
    let (server, room) = (target.server.clone(), target.room.clone());
    // An audio packet waits up to --max-delay for the face packet behind it: one message for both.
    let publisher =
        Publisher::new(target, args.retries).with_max_delay(Duration::from_secs_f64(args.max_delay / 1000.0));
    let (tx, rx) = mpsc::channel::<Packet>(64);
    let kf = publisher.keyframe();
    // The input is checked (opened, first frame read, initial points loaded)
    // before any connection attempt: a missing file is one line at once, not
    // after the connection's retries.
    let (ready_tx, ready) = std::sync::mpsc::sync_channel::<()>(1);
    let producer = std::thread::spawn(move || -> anyhow::Result<()> {
        match source {
            Source::Replay(packets) => {
                let _ = ready_tx.send(());
                replay(packets, &tx, args.realtime, args.max_rate, args.repeat)
            }
            Source::Live => live(&args, &tx, &kf, ready_tx),
        }
    });
    if ready.recv().is_err() {
        // The producer gave up before it was ready: its error is the one to show.
        producer.join().map_err(|_| anyhow::anyhow!("the tracking thread panicked"))??;
        bail!("the input ended before its first frame");
    }
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let sent = rt.block_on(publish(&publisher, rx, &server, &room));
    // The producer stops on its own once the receiver is gone.
    let produced = producer.join().map_err(|_| anyhow::anyhow!("the tracking thread panicked"))?;
    let stats = sent?;
    produced?;
    eprintln!(
        "sent {} packets ({} bytes, {} messages) in {:.1} s, {} reconnects, {} P-frames skipped to resume at an I-frame",
        stats.packets,
        stats.bytes,
        stats.messages,
        stats.elapsed.as_secs_f64(),
        stats.reconnects,
        stats.skipped
    );
    Ok(())
}

fn replay(
    packets: Vec<Packet>,
    tx: &mpsc::Sender<Packet>,
    realtime: bool,
    max_rate: f64,
    repeat: bool,
) -> anyhow::Result<()> {
    let fps = match packets.first() {
        Some(Packet::Header(h)) if h.fps > 0.0 => f64::from(h.fps),
        _ => 25.0,
    };
    let start = Instant::now();
    let mut n = 0u64;
    let mut lap = Lap::default();
    // Audio frame length (µs) of the stream in play, for pacing its audio packets.
    let mut audio_us = None;
    let mut pass = packets.clone().into_iter();
    loop {
        let Some(mut p) = pass.next() else {
            if !repeat {
                break;
            }
            lap.next_lap();
            pass = packets.clone().into_iter();
            continue;
        };
        if repeat && let Packet::End { frames, .. } = p {
            lap.len = lap.len.max(frames);
            continue;
        }
        // Later laps go on as the same stream: a viewer who joins later gets
        // the header and the keyframe from the relay, not from every lap.
        if lap.index > 0 && matches!(p, Packet::Header(_) | Packet::Keyframe(_) | Packet::Patch(_)) {
            continue;
        }
        match &mut p {
            Packet::Header(h) => {
                // Frames are dated from the epoch: make it now, so viewers measure real latency.
                h.epoch_us = now_us();
                audio_us = h.audio.map(|a| f64::from(a.frame_us));
            }
            Packet::Audio(a) => {
                // A later lap's voice goes on after the last lap's, on the
                // stream's one clock, as its frames do.
                if let Some(us) = audio_us.filter(|&us| us > 0.0) {
                    let base = (f64::from(lap.frame_base) / fps * 1e6 / us).round() as u32;
                    a.index = a.index.saturating_add(base);
                    // Sent once its last sample would have been captured.
                    if realtime {
                        pace(start, (f64::from(a.index) + 1.0) * us / 1e6);
                    }
                }
            }
            Packet::Frame(f) => {
                n += 1;
                let last = lap.frame(f);
                let due = if realtime { f64::from(last) / fps } else { n as f64 / max_rate };
                pace(start, due);
            }
            Packet::KeepAlive { seq, next } => {
                lap.len = lap.len.max(*next);
                *next = next.saturating_add(lap.frame_base);
                *seq = (*seq + lap.seq_base) % fap::packet::SEQ_MODULO;
            }
            _ => {}
        }
        if tx.blocking_send(p).is_err() {
            return Ok(());
        }
    }
    Ok(())
}

/// Where a `--loop` replay is: each lap's frames and packet numbers go on
/// from the last lap's, so the stream never restarts (a restart is a new
/// header, and a new header makes the relay drop the cached keyframe).
#[derive(Default)]
struct Lap {
    /// Laps done.
    index: u32,
    /// Added to this lap's frame numbers.
    frame_base: u32,
    /// Added to this lap's packet numbers (mod 32).
    seq_base: u8,
    /// Frames of the recording (its End's count, or past its last packet).
    len: u32,
    /// Frame number the next P packet's skip counts from, in this lap's own numbering.
    next_frame: u32,
    /// Frame packets of the recording.
    packets: u32,
}

impl Lap {
    /// Renumbers `f` for this lap; returns its last frame's number (for pacing).
    fn frame(&mut self, f: &mut fap::packet::FramePacket) -> u32 {
        let first = match &mut f.start {
            fap::packet::Start::Intra(i) => {
                let own = *i;
                *i = own.saturating_add(self.frame_base);
                own
            }
            fap::packet::Start::After(skip) => self.next_frame.saturating_add(*skip),
        };
        self.next_frame = first.saturating_add(u32::from(f.count));
        self.len = self.len.max(self.next_frame);
        if self.index == 0 {
            self.packets += 1;
        }
        f.seq = (f.seq + self.seq_base) % fap::packet::SEQ_MODULO;
        self.frame_base.saturating_add(self.next_frame.saturating_sub(1))
    }

    fn next_lap(&mut self) {
        self.index += 1;
        self.frame_base = self.frame_base.saturating_add(self.len);
        self.seq_base =
            ((u32::from(self.seq_base) + self.packets) % u32::from(fap::packet::SEQ_MODULO)) as u8;
        self.next_frame = 0;
    }
}

/// Tracks and encodes a sequence; says `ready` once the input has opened and
/// its first frame and initial points are loaded.
fn live(
    args: &Args,
    tx: &mpsc::Sender<Packet>,
    keyframe: &AtomicBool,
    ready: std::sync::mpsc::SyncSender<()>,
) -> anyhow::Result<()> {
    let seq = &args.input;
    let mut src = sender::input::FrameSource::open(seq)?;
    let first = src.next().with_context(|| format!("{}: no frames", seq.display()))??;
    let init = sender::initial_points(seq, args.init.as_deref(), args.face, &first)?;
    // The voice, coded as the frames go: sample 0 is frame 0's.
    let mic = match args.audio.pcm(seq.is_dir().then_some(seq.as_path()))? {
        Some(pcm) => super::live::Mic::Wav(pcm),
        None => super::live::Mic::None,
    };
    let _ = ready.send(());
    let opts = super::live::Opts {
        realtime: args.realtime,
        max_rate: args.max_rate,
        fps: sender::input::fps_or_default(args.fps.or(src.fps()), src.name()),
        face: args.face,
        latency_frames: args.latency_frames,
        max_delay: args.max_delay,
        bitrate: args.audio.bitrate(),
        keyframe_kbps: args.keyframe_kbps,
    };
    let mut sink = super::live::Sink { tx, record: None };
    super::live::run(src, first, init, &opts, mic, &mut sink, keyframe, &AtomicBool::new(false))
}

/// The keyframe of a live stream: frame 1 with its face at its initial
/// points, in colour when the input has it (`colour`), else its luma. A frame
/// whose face does not fit is a warning, not the end of the call: the
/// cartoon still plays.
pub(crate) fn live_keyframe(
    colour: Option<image::RgbImage>,
    first: &sender::input::Frame,
    init: &fap::FcpSet,
) -> Option<Vec<u8>> {
    let img = match colour {
        Some(rgb) => Ok(image::DynamicImage::ImageRgb8(rgb)),
        None => super::encode::frame_image(first),
    };
    let made = img.and_then(|img| {
        Ok(sender::keyframe::keyframe(&img, init, sender::keyframe::KEYFRAME_BUDGET)?.encode())
    });
    match made {
        Ok(blob) => Some(blob),
        Err(e) => {
            tracing::warn!("no keyframe (the viewers draw the cartoon): {e:#}");
            None
        }
    }
}

/// Runs `publisher` with a spinner showing what has been sent.
pub(crate) async fn publish(
    publisher: &Publisher,
    rx: mpsc::Receiver<Packet>,
    server: &str,
    room: &str,
) -> Result<PublishStats, PublishError> {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_message(format!("connecting to {server}"));
    let sent = publisher
        .run(rx, |st| {
            bar.set_message(format!("{} packets, {} bytes sent to room {room}", st.packets, st.bytes));
            bar.tick();
        })
        .await;
    bar.finish_and_clear();
    sent
}
