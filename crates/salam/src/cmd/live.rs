//! The live sending loop `salam send` (a sequence) and `salam call` (a
//! camera and a microphone) share: track each frame, re-initialise when the
//! face is lost, code the FAPs and the voice on one clock, choose the
//! appearance patches when there is a keyframe, and hand the packets to the
//! publisher (and to a recording, when asked).

use anyhow::Context;
use fap::packet::Packet;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// How the loop paces and codes; what `send` and `call` flags become.
pub struct Opts {
    /// Pace at the frame rate (a file played as a camera would give it).
    pub realtime: bool,
    /// Frames per second at most when not realtime.
    pub max_rate: f64,
    /// The stream's frame rate.
    pub fps: f64,
    /// Which face the automatic restart takes (1 = leftmost).
    pub face: Option<usize>,
    /// Look-ahead frames of the encoder (None: 100 ms worth).
    pub latency_frames: Option<usize>,
    /// Batching delay, ms (frames per packet).
    pub max_delay: f64,
    /// Opus rate, bit/s.
    pub bitrate: i32,
    /// The keyframe's share of the link, kbit/s ([`KEYFRAME_KBPS`]).
    pub keyframe_kbps: f64,
}

/// How fast the keyframe's pieces go out by default, kbit/s: as much as
/// the voice takes, so on a thin link the photo fills in over its first
/// seconds (12 kB in 16 s) while the face moves live, instead of queueing
/// seconds of picture in front of every frame (`tests/bad_link.rs`: 12 kB
/// at once through 16 kbit/s is 6 s of latency at the call's start).
pub const KEYFRAME_KBPS: f64 = 6.0;

/// Bytes of keyframe per piece live: a piece holds the frames behind it
/// for its time on the link (1 kB: half a second at 16 kbit/s; 256 B: an
/// eighth), and pieces may be any size (SPEC §4.4).
const LIVE_PIECE: usize = 256;

/// Where the voice comes from.
pub enum Mic {
    /// No voice in the stream.
    None,
    /// A WAV whose sample 0 is frame 0's: taken as the frames go.
    Wav(Vec<i16>),
    /// A live microphone: chunks of 16 kHz mono samples as they are captured,
    /// sample 0 of the first chunk captured at `epoch`-relative wall time.
    Live(std::sync::mpsc::Receiver<Vec<i16>>),
}

impl Mic {
    fn is_some(&self) -> bool {
        !matches!(self, Mic::None)
    }
}

/// Where the packets go: the publisher's queue, and a copy for `--record`.
pub struct Sink<'a> {
    /// The publisher's queue; closed when the connection gave up.
    pub tx: &'a mpsc::Sender<Packet>,
    /// Every packet sent, as a `.salam` file's bytes (header included).
    pub record: Option<Vec<u8>>,
}

impl Sink<'_> {
    /// Sends one packet; false once nobody is listening.
    pub fn send(&mut self, p: Packet) -> bool {
        if let Some(r) = self.record.as_mut() {
            fap::container::append(r, &p);
        }
        self.tx.blocking_send(p).is_ok()
    }
}

/// Sleeps until `due_s` after `start`.
pub fn pace(start: Instant, due_s: f64) {
    let due = start + Duration::from_secs_f64(due_s.max(0.0));
    let now = Instant::now();
    if due > now {
        std::thread::sleep(due - now);
    }
}

/// Tracks and codes `src` (whose frame 1 was `first`, with points `init`)
/// until it ends or `stop` is set, then ends the stream. `keyframe` is the
/// relay's I-frame request.
#[allow(clippy::too_many_arguments)]
pub fn run(
    mut src: sender::input::FrameSource,
    first: sender::input::Frame,
    init: fap::FcpSet,
    opts: &Opts,
    mut mic: Mic,
    sink: &mut Sink<'_>,
    keyframe: &AtomicBool,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let fps = opts.fps;
    let (w, h) = (first.width.min(65535) as u16, first.height.min(65535) as u16);
    // The photo for texture mode, as `salam encode --keyframe` makes it:
    // its pieces follow the frame packets one by one, so the cartoon starts at once.
    let blob = super::send::live_keyframe(src.first_colour(), &first, &init);
    let mut pieces: std::collections::VecDeque<Packet> =
        blob.as_deref().map(|b| fap::packet::keyframe_packets(b, LIVE_PIECE).into()).unwrap_or_default();
    // A live call must survive the face leaving the frame: re-initialise.
    let mut tracker = sender::reinit::Reinit::new(
        sender::Method::default(),
        sender::Params::default(),
        &first,
        &init,
        opts.face,
    );
    let start = Instant::now();
    let epoch = super::send::now_us();
    let params = fap::codec::Params {
        frames_per_packet: super::send::frames_per_packet(opts.max_delay, fps),
        ..fap::codec::Params::default()
    };
    let mut venc = if mic.is_some() { Some(voice::VoiceEncoder::new(opts.bitrate)?) } else { None };
    let mut wav_at = 0usize;
    let mut mic_started = false;
    let mut skipped = 0u64;
    let enc = fap::codec::Encoder::new(params, &init, fps as f32, w, h)
        .with_epoch(epoch)
        .with_audio(venc.as_ref().map(|_| voice::format()));
    let header = enc.header();
    // Patches need the keyframe they are drawn over; `salam encode --patches`'s chooser and budget.
    let mut patches = match (&header, blob.as_deref()) {
        (Packet::Header(h), Some(b)) => {
            sender::patches_live::LiveChooser::new(h, b, sender::patches::Params::default())
                .inspect_err(|e| tracing::warn!("no appearance patches: {e}"))
                .ok()
        }
        _ => None,
    };
    if !sink.send(header) {
        return Ok(());
    }
    let lag = opts.latency_frames.unwrap_or_else(|| fap::clip::default_latency_frames(fps));
    let mut enc = fap::clip::Live::new(enc, Some(lag));
    // Capture time: when realtime, when the frame was due (a camera's clock);
    // otherwise frames are numbered one after another.
    let kf_bytes_per_us = opts.keyframe_kbps.max(0.0) * 1e3 / 8.0 / 1e6;
    let mut pieces_sent = 0usize;
    let mut frame = |sink: &mut Sink<'_>,
                     patches: &mut Option<sender::patches_live::LiveChooser>,
                     fcps: &fap::FcpSet,
                     conf: &[f32; fap::NUM_FCP],
                     captured: u64| {
        if keyframe.swap(false, Ordering::Relaxed) {
            enc.encoder().request_intra();
        }
        // The pieces sent so far may not be ahead of the keyframe's rate
        // (one piece is always allowed: the photo starts at once).
        let due = (kf_bytes_per_us * captured.saturating_sub(epoch) as f64) as usize + LIVE_PIECE;
        enc.push(fcps, Some(conf), captured).into_iter().all(|p| {
            let is_frame = matches!(p, Packet::Frame(_));
            if !send_patches(sink, patches, &p) {
                return false;
            }
            if !is_frame || pieces_sent + LIVE_PIECE > due {
                return sink.send(p);
            }
            sink.send(p)
                && pieces.pop_front().is_none_or(|k| {
                    pieces_sent += LIVE_PIECE;
                    sink.send(k)
                })
        })
    };
    if let Some(c) = patches.as_mut() {
        c.camera(epoch, first.data.clone());
    }
    if !frame(sink, &mut patches, &init, &[1.0; fap::NUM_FCP], epoch) {
        return Ok(());
    }
    for (i, f) in src.by_ref().enumerate() {
        if stop.load(Ordering::Relaxed) {
            break;
        }
        let k = i + 1;
        pace(start, if opts.realtime { k as f64 / fps } else { 0.0 });
        let captured = if opts.realtime { super::send::now_us() } else { 0 };
        // Realtime: the voice is what a microphone would have given by now,
        // however long the tracker took; otherwise by frame k's time.
        let heard_s = if opts.realtime { start.elapsed().as_secs_f64() } else { k as f64 / fps };
        if let Some(venc) = venc.as_mut() {
            let pcm = match &mut mic {
                Mic::Wav(pcm) => {
                    let upto = ((heard_s * f64::from(voice::SAMPLE_RATE)) as usize).min(pcm.len());
                    let part = pcm[wav_at.min(upto)..upto].to_vec();
                    wav_at = upto.max(wav_at);
                    part
                }
                Mic::Live(rx) => {
                    let part: Vec<i16> = rx.try_iter().flatten().collect();
                    if !mic_started && !part.is_empty() {
                        // The first samples were captured about their own length
                        // ago: their audio frame is the one that time falls in.
                        mic_started = true;
                        let age_us = part.len() as f64 * 1e6 / f64::from(voice::SAMPLE_RATE);
                        let at_us = (super::send::now_us().saturating_sub(epoch)) as f64 - age_us;
                        venc.start_at((at_us.max(0.0) / f64::from(voice::FRAME_US)).round() as u32);
                    }
                    part
                }
                Mic::None => Vec::new(),
            };
            for a in venc.push(&pcm)? {
                if !sink.send(Packet::Audio(a)) {
                    return Ok(());
                }
            }
        }
        let f = f?;
        // A tracker slower than the frames drops frames, as a camera call
        // must: a frame more than one frame late is skipped (the encoder
        // numbers frames by capture time, so the gap is in the stream).
        if opts.realtime && start.elapsed().as_secs_f64() > (k as f64 + 1.0) / fps {
            skipped += 1;
            continue;
        }
        let (p, c, _) = tracker.track(&f);
        if let Some(ch) = patches.as_mut() {
            ch.camera(captured, f.data.clone());
        }
        if !frame(sink, &mut patches, &p, &c, captured) {
            return Ok(());
        }
        if !opts.realtime {
            pace(start, k as f64 / opts.max_rate.max(fps));
        }
    }
    if let Some(venc) = venc.as_mut() {
        for a in venc.finish()? {
            let _ = sink.send(Packet::Audio(a));
        }
    }
    // The last frames first (the photo's unsent pieces must not hold
    // them), then the pieces, then the end.
    let mut last: Vec<Packet> = enc.finish();
    let end = last.iter().rposition(|p| matches!(p, Packet::End { .. })).map(|i| last.remove(i));
    for p in last.into_iter().chain(pieces.drain(..)).chain(end) {
        let _ = send_patches(sink, &mut patches, &p) && sink.send(p);
    }
    if let Some(s) = patches.as_ref().map(|c| c.stats()) {
        tracing::info!(
            "patches: {} mouth, {} right eye, {} left eye, {} B",
            s.patches[0],
            s.patches[1],
            s.patches[2],
            s.bytes
        );
    }
    if skipped > 0 {
        tracing::warn!("{skipped} frames not tracked: the tracker was slower than the frames");
    }
    Ok(())
}

/// Sends the patches the chooser wants before `p`; false once nobody is
/// listening. A chooser that fails is dropped with a warning: the call goes
/// on without patches.
fn send_patches(
    sink: &mut Sink<'_>,
    patches: &mut Option<sender::patches_live::LiveChooser>,
    p: &Packet,
) -> bool {
    let Some(c) = patches.as_mut() else { return true };
    match c.before(p) {
        Ok(list) => list.into_iter().all(|x| sink.send(Packet::Patch(x))),
        Err(e) => {
            tracing::warn!("appearance patches stopped: {e}");
            *patches = None;
            true
        }
    }
}

/// Writes a recording made by [`Sink`] as a `.salam` file.
pub fn write_record(path: &std::path::Path, bytes: Vec<u8>) -> anyhow::Result<()> {
    let mut out = fap::container::write(&[]);
    out.extend_from_slice(&bytes);
    std::fs::write(path, out).with_context(|| format!("{}: cannot write", path.display()))
}
