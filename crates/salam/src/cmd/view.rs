//! `salam view`: follow every stream of a relay room, decode it, keep a
//! `decoded.json` per stream current (tracks layout, design.md §3), print live
//! statistics, and with `--out` render the frames when the streams end.

use anyhow::Context;
use client::{Event, Follower, classify, connect, control_message};
use fap::packet::Packet;
use fap::{FcpSet, NUM_FCP, Tracks};
use futures_util::{SinkExt, StreamExt};
use server::control::{ClientMsg, ConnId, ServerMsg, StreamInfo};
use server::token::Role;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// Arguments of `salam view`.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    room: super::room::RoomArgs,
    /// Output folder: DIR/<stream>/decoded.json, and at the end rendered frames DIR/<stream>/frames/
    /// (texture mode when the stream carries a keyframe, saved as DIR/<stream>/keyframe.png)
    /// and the decoded voice DIR/<stream>/voice.wav (when the stream has one).
    /// Without it decoded.json files go to ./<stream>/ and nothing is rendered.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print per-second bitrate, packet rate, capture→decode latency and resyncs per stream.
    #[arg(long)]
    stats: bool,
    /// Stop after this many seconds even if streams are still live (everything written, exit 0).
    #[arg(long)]
    duration: Option<f64>,
}

/// One followed stream.
struct Followed {
    info: StreamInfo,
    dir: PathBuf,
    /// Decoding and resync at an I-frame (`client::Follower`).
    follow: Follower,
    frames: Vec<FcpSet>,
    lost: Vec<bool>,
    /// The stream's keyframe pieces, and the whole image once they are in.
    keyframe_parts: fap::packet::KeyframeAssembler,
    keyframe: Option<Vec<u8>>,
    /// The stream's appearance patches, each with the first frame it is drawn at.
    patches: Vec<(usize, fap::patch::Patch)>,
    dirty: bool,
    /// Frames in decoded.json as last written.
    written: usize,
    packets: u64,
    bytes: u64,
    win_packets: u64,
    win_bytes: u64,
    win_latency_ms: Vec<f64>,
    /// The decoded voice (sample 0 at frame 0's time), when the header announced one.
    voice: Option<voice::Track>,
    /// Audio packets received.
    audio_packets: u64,
}

/// Streams up to this many frames (a minute at 25 fps) get decoded.json
/// rewritten every second.
const REWRITE_EVERY_TICK: usize = 1500;

/// Whether the once-a-second tick rewrites a decoded.json that holds `written`
/// frames now that `len` are decoded. Past [`REWRITE_EVERY_TICK`] frames only
/// once the stream has grown by half: the sizes written then grow
/// geometrically, so a call's rewrites cost a constant times its final file
/// (a rewrite every second would be quadratic in the call's length).
fn rewrite_due(len: usize, written: usize) -> bool {
    len > written && (len <= REWRITE_EVERY_TICK || len >= written + written / 2)
}

fn dir_name(info: &StreamInfo) -> String {
    let clean: String = info
        .name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
        .collect();
    format!("{}-{}", info.id, clean)
}

impl Followed {
    fn new(info: StreamInfo, root: &Path) -> Self {
        Self {
            dir: root.join(dir_name(&info)),
            info,
            follow: Follower::default(),
            frames: Vec::new(),
            lost: Vec::new(),
            keyframe_parts: Default::default(),
            keyframe: None,
            patches: Vec::new(),
            dirty: false,
            written: 0,
            packets: 0,
            bytes: 0,
            win_packets: 0,
            win_bytes: 0,
            win_latency_ms: Vec::new(),
            voice: None,
            audio_packets: 0,
        }
    }

    /// Writes DIR/<stream>/voice.wav if the stream carried a voice.
    fn write_voice(&self) -> anyhow::Result<Option<PathBuf>> {
        let Some(t) = self.voice.as_ref().filter(|t| !t.samples().is_empty()) else { return Ok(None) };
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("{}: cannot create", self.dir.display()))?;
        let path = self.dir.join("voice.wav");
        voice::write_wav(&path, t.samples(), voice::SAMPLE_RATE)
            .with_context(|| format!("{}: cannot write", path.display()))?;
        Ok(Some(path))
    }

    /// Rewrites decoded.json if it is due ([`rewrite_due`]), or at once with `now`.
    fn write_if_due(&mut self, now: bool) -> anyhow::Result<()> {
        if now || rewrite_due(self.frames.len(), self.written) {
            self.write()?;
        }
        Ok(())
    }

    /// Writes decoded.json atomically (tmp + rename) so a reader never sees half a file.
    fn write(&mut self) -> anyhow::Result<()> {
        if !self.dirty || self.frames.is_empty() {
            return Ok(());
        }
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("{}: cannot create", self.dir.display()))?;
        let fps = self.follow.header().map_or(25.0, |h| f64::from(h.fps));
        let any_lost = self.lost.iter().any(|&l| l);
        let t = Tracks {
            fps,
            frames: self.frames.clone(),
            confidence: any_lost
                .then(|| self.lost.iter().map(|&l| [if l { 0.0 } else { 1.0 }; NUM_FCP]).collect()),
            size: self
                .follow
                .header()
                .filter(|h| h.width > 0 && h.height > 0)
                .map(|h| (u32::from(h.width), u32::from(h.height))),
        };
        let path = self.dir.join("decoded.json");
        let tmp = self.dir.join(".decoded.json.tmp");
        std::fs::write(&tmp, t.to_json()).with_context(|| format!("{}: cannot write", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("{}: cannot write", path.display()))?;
        self.dirty = false;
        self.written = self.frames.len();
        Ok(())
    }

    /// Writes the stream's keyframe as DIR/keyframe.png (the picture texture
    /// mode warps, on the frame's canvas); its path, or `None` without one.
    fn write_keyframe(&self, h: &fap::packet::StreamHeader) -> anyhow::Result<Option<String>> {
        let Some(blob) = &self.keyframe else { return Ok(None) };
        let canvas = match receiver::player::keyframe_canvas(blob, u32::from(h.width), u32::from(h.height)) {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!("stream {}: bad keyframe ({e}); rendering the cartoon", self.info.id);
                return Ok(None);
            }
        };
        let path = self.dir.join("keyframe.png");
        canvas.save(&path).with_context(|| format!("{}: cannot write", path.display()))?;
        Ok(Some(path.display().to_string()))
    }

    /// Feeds one packet; returns true when the publisher should be asked for an I-frame.
    fn packet(&mut self, p: Packet, raw_len: usize) -> bool {
        self.packets += 1;
        self.bytes += raw_len as u64;
        self.win_packets += 1;
        self.win_bytes += raw_len as u64;
        match &p {
            Packet::Header(h) => {
                self.keyframe_parts.reset();
                self.keyframe = None;
                self.patches.clear();
                // A (re)started stream: a new voice track on its clock.
                self.voice = h.audio.and_then(|f| {
                    voice::Track::new(&f)
                        .map_err(|e| tracing::warn!("stream {}: voice not decoded: {e}", self.info.id))
                        .ok()
                });
            }
            Packet::Keyframe(k) => self.keyframe = self.keyframe_parts.add(k).or(self.keyframe.take()),
            // Drawn from the next frame decoded (a late joiner gets the bank before its first).
            Packet::Patch(x) => self.patches.push((self.frames.len(), x.clone())),
            _ => {}
        }
        let step = self.follow.packet(p);
        if let (Some(a), Some(t)) = (&step.audio, self.voice.as_mut()) {
            self.audio_packets += 1;
            if let Err(e) = t.add(a) {
                tracing::warn!("stream {}: audio frame {}: {e}", self.info.id, a.index);
            }
        }
        if let (Some(h), Some(last)) = (self.follow.header(), step.frames.last()) {
            let lat = super::send::now_us().saturating_sub(h.time_us(last.index)) as f64 / 1000.0;
            self.win_latency_ms.push(lat);
        }
        for d in &step.frames {
            self.frames.push(d.fcps);
            self.lost.push(d.face_lost);
        }
        self.dirty |= !step.frames.is_empty();
        step.ask_keyframe
    }

    fn stats_line(&mut self, t: f64) -> String {
        let mut l = std::mem::take(&mut self.win_latency_ms);
        l.sort_by(f64::total_cmp);
        let q = |p: f64| if l.is_empty() { f64::NAN } else { l[((l.len() - 1) as f64 * p).round() as usize] };
        let line = format!(
            "[{t:6.1} s] stream {} {:?}: {:.2} kbit/s, {} pkt/s, latency p50 {:.2} ms p99 {:.2} ms, resyncs {}, frames {}",
            self.info.id,
            self.info.name,
            self.win_bytes as f64 * 8.0 / 1000.0,
            self.win_packets,
            q(0.5),
            q(0.99),
            self.follow.resyncs(),
            self.frames.len()
        );
        self.win_bytes = 0;
        self.win_packets = 0;
        line
    }
}

/// Runs `salam view`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rt = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    let root = args.out.clone().unwrap_or_else(|| PathBuf::from("."));
    let streams = rt.block_on(follow(&args, &root))?;
    if args.out.is_some() {
        for s in streams.values() {
            let Some(h) = s.follow.header() else { continue };
            if s.frames.is_empty() {
                continue;
            }
            let texture = s.write_keyframe(h)?;
            let neutral = fap::codec::Decoder::new(h).ok().map(|d| d.codec_header().model.clone());
            let patches = match (&texture, neutral) {
                (Some(_), Some(n)) if !s.patches.is_empty() => Some((n, s.patches.clone())),
                _ => None,
            };
            let a = super::render::Args {
                input: s.dir.join("decoded.json"),
                out: s.dir.join("frames"),
                texture,
                patches,
                side_by_side: None,
                size: None,
                frame_size: (h.width > 0 && h.height > 0).then(|| format!("{}x{}", h.width, h.height)),
                format: vec![super::render::Format::Png],
                mirrored: false,
                wireframe: false,
            };
            super::render::run(a).with_context(|| format!("rendering stream {}", s.info.id))?;
        }
    }
    for s in streams.values() {
        eprintln!(
            "stream {} {:?}: {} packets, {} frames, {} resyncs -> {}",
            s.info.id,
            s.info.name,
            s.packets,
            s.frames.len(),
            s.follow.resyncs(),
            s.dir.join("decoded.json").display()
        );
        if let Some(t) = s.voice.as_ref().filter(|_| args.out.is_some() && s.audio_packets > 0) {
            eprintln!(
                "stream {} voice: {} audio packets, {:.2} s, {} concealed -> {}",
                s.info.id,
                s.audio_packets,
                t.samples().len() as f64 / f64::from(voice::SAMPLE_RATE),
                t.concealed,
                s.dir.join("voice.wav").display()
            );
        }
    }
    Ok(())
}

async fn follow(args: &Args, root: &Path) -> anyhow::Result<BTreeMap<ConnId, Followed>> {
    let target = args.room.target(Role::View);
    let mut ws = connect(&target).await.with_context(|| format!("connecting to {}", target.server))?;
    let t0 = Instant::now();
    let deadline = args.duration.map(|d| tokio::time::Instant::now() + Duration::from_secs_f64(d.max(0.0)));
    let mut streams: BTreeMap<ConnId, Followed> = BTreeMap::new();
    let mut tick = tokio::time::interval(Duration::from_secs(1));
    let bar = indicatif::ProgressBar::new_spinner();
    if args.stats {
        bar.finish_and_clear();
    } else {
        bar.set_message(format!("waiting for streams in room {}", args.room.room));
    }
    let ctrl_c = tokio::signal::ctrl_c();
    tokio::pin!(ctrl_c);
    let result: anyhow::Result<()> = loop {
        let msg = tokio::select! {
            m = ws.next() => m,
            _ = tick.tick() => {
                for s in streams.values_mut() {
                    s.write_if_due(false)?;
                    if args.stats && !s.follow.ended() {
                        println!("{}", s.stats_line(t0.elapsed().as_secs_f64()));
                    }
                }
                if !args.stats {
                    let frames: usize = streams.values().map(|s| s.frames.len()).sum();
                    bar.set_message(format!("{} streams, {frames} frames decoded", streams.len()));
                    bar.tick();
                }
                continue;
            }
            _ = async { match deadline { Some(d) => tokio::time::sleep_until(d).await, None => std::future::pending().await } } => break Ok(()),
            _ = &mut ctrl_c => break Ok(()),
        };
        let ev = match msg {
            None => break Err(anyhow::anyhow!("the relay went away")),
            Some(Err(e)) => break Err(anyhow::anyhow!("websocket: {e}")),
            Some(Ok(m)) => match classify(m) {
                Ok(Some(ev)) => ev,
                Ok(None) => continue,
                Err(e) => break Err(e.into()),
            },
        };
        match ev {
            Event::Control(ServerMsg::Welcome { streams: list, .. }) => {
                for i in list {
                    streams.entry(i.id).or_insert_with(|| Followed::new(i, root));
                }
            }
            Event::Control(ServerMsg::StreamStarted(i)) => {
                let s = streams.entry(i.id).or_insert_with(|| Followed::new(i.clone(), root));
                s.info = i;
            }
            Event::Control(ServerMsg::StreamEnded { stream }) => {
                if let Some(s) = streams.get_mut(&stream) {
                    s.follow.end();
                }
            }
            Event::Control(_) => {}
            Event::Packet { stream, packet, raw } => {
                let s = streams.entry(stream).or_insert_with(|| {
                    let info = StreamInfo { id: stream, name: String::new(), fps: 0.0, width: 0, height: 0 };
                    Followed::new(info, root)
                });
                if s.packet(packet, raw.len()) {
                    let _ = ws.send(control_message(&ClientMsg::KeyframeRequest { stream })).await;
                }
            }
            Event::Closed { code, reason } => {
                if streams.values().all(|s| s.follow.ended()) && !streams.is_empty() {
                    break Ok(());
                }
                break Err(anyhow::anyhow!("relay closed the connection ({code:?}): {reason}"));
            }
        }
        if !streams.is_empty() && streams.values().all(|s| s.follow.ended()) {
            break Ok(());
        }
    };
    bar.finish_and_clear();
    for s in streams.values_mut() {
        s.dirty |= !s.frames.is_empty();
        s.write()?;
        if args.out.is_some() {
            s.write_voice()?;
        }
    }
    let _ = tokio::time::timeout(Duration::from_secs(1), ws.close(None)).await;
    result?;
    if streams.is_empty() {
        eprintln!("salam view: no stream appeared in room {}", args.room.room);
    }
    Ok(streams)
}

#[cfg(test)]
mod tests {
    use super::rewrite_due;

    #[test]
    fn rewrites_cost_linear_in_the_call() {
        // One hour at 25 fps, one tick a second.
        let (mut written, mut frames_written) = (0usize, 0usize);
        let mut writes = 0;
        for t in 1..=3600 {
            let len = 25 * t;
            if rewrite_due(len, written) {
                written = len;
                frames_written += len;
                writes += 1;
            }
        }
        let last = 25 * 3600;
        // Every tick for the first minute, then a growing interval; the final write happens at the end.
        assert!(writes < 60 + 20, "{writes} rewrites");
        assert!(
            frames_written <= 1500 * 60 + 3 * last,
            "{frames_written} frames rewritten for a {last}-frame call"
        );
        assert!(!rewrite_due(10, 10), "nothing new: no rewrite");
        assert!(rewrite_due(10, 0));
    }
}
