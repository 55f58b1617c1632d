//! `salam encode`: track a sequence (or read tracks) and code it into a
//! `.salam` stream; reports the rate, the coding error and bits per FAP.

use anyhow::{Context, bail};
use fap::clip::Planner;
use fap::codec::{Params, coding_error, decode_packets};
use fap::packet::Packet;
use fap::schema::{FcpSet, Schema, iod};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Bytes each websocket message costs on the wire besides the packet, when
/// reporting wire rates: websocket frame header 6 (client → relay: 2 + the
/// 4-byte mask; relay → viewer 2, plus the relay's 4-byte stream id) + TCP
/// 20 + IPv4 20 + Ethernet 14 (without preamble, FCS or gap) — one segment
/// per message, ACKs not counted (they travel the other way).
pub const WIRE_OVERHEAD_BYTES: u64 = 60;

/// Code tracked FCPs into a .salam stream of MPEG-4 FAPs.
///
/// INPUT is a sequence (frame folder / .y4m / - for stdin; the tracker runs),
/// a tracks.json / fcp_gt.json (fcp29), or a landmarks_ref.json (ibug68,
/// converted through the schema). Prints frames, bits, payload and wire
/// kbit/s, the coding error (decoded vs input FCPs, % of inter-ocular
/// distance) and the bits spent per FAP.
#[derive(clap::Args)]
pub struct Args {
    /// Sequence folder, .y4m, -, or a tracks/landmarks JSON file.
    input: PathBuf,
    /// Output .salam file.
    #[arg(long)]
    out: PathBuf,
    /// Quantiser scale: every step is Q × ES0/1024 px, head steps a third of that (larger = fewer
    /// bits, more error; the file encoder spends a mean error of 0.95 % IOD × Q/32).
    #[arg(long, default_value_t = Params::default().qscale)]
    qscale: u16,
    /// An I-frame at least every N frames (late joiners wait at most N frames).
    #[arg(long, default_value_t = Params::default().keyint)]
    keyint: u32,
    /// Frames per packet, 1–16 (default: 16 for a file, which no one
    /// watches live, 1 with --live; `salam send` replays a file's packets
    /// as they are, so use 1 for a low-latency replay).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=16))]
    frames_per_packet: Option<u8>,
    /// Send a keyframe for texture mode: frame 1 of the sequence (or IMAGE), whole and in colour where it has colour, the face at full detail, ≤ 12 kB of JPEG.
    #[arg(long, num_args = 0..=1, value_name = "IMAGE")]
    keyframe: Option<Option<PathBuf>>,
    /// Frame rate (default: y4m header / meta.json / the tracks file / 25).
    #[arg(long)]
    fps: Option<f64>,
    /// Initial FCPs when INPUT is a sequence: fcp_init.json (fcp29), an
    /// iBUG-68 .pts or 68-point JSON, or `auto` to find the face (default
    /// SEQ/fcp_init.json when it exists, else `auto`), as `salam track` takes.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Which face `auto` takes when the frame has several (1 = leftmost).
    #[arg(long)]
    face: Option<usize>,
    /// Print one JSON object instead of the human report.
    #[arg(long)]
    json: bool,
    /// Code as a live call does (`salam send`): track frame by frame and
    /// encode with a few frames of look-ahead (--latency-frames). By default
    /// a file is tracked whole (zero-phase smoothing) and every level is
    /// chosen over the whole clip; the bitstream is the same.
    #[arg(long)]
    live: bool,
    /// With --live: frames of look-ahead, each adding a frame of latency
    /// (default: as many as fit in 100 ms — 3 at 30 fps, 2 at 25).
    #[arg(long, requires = "live")]
    latency_frames: Option<usize>,
    /// Send appearance patches of the mouth and eyes (issue 29; needs
    /// --keyframe and a sequence): the encoder renders what the receivers
    /// will draw, and sends a region of the camera frame where it stays wrong.
    #[arg(long, requires = "keyframe")]
    patches: bool,
    /// With --patches: mean luma error (0–255) over a region above which it is wrong.
    #[arg(long, requires = "patches", default_value_t = sender::patches::Params::default().threshold)]
    patch_threshold: f32,
    /// With --patches: patch bytes per second of stream, on average.
    #[arg(long, requires = "patches", default_value_t = sender::patches::Params::default().bytes_per_s)]
    patch_bytes_per_s: f64,
    /// With --patches: most samples across a mouth patch (eye patches: half).
    #[arg(long, requires = "patches", default_value_t = sender::patches::Params::default().mouth_side)]
    patch_side: u16,
    #[command(flatten)]
    audio: AudioArgs,
}

/// The voice options `encode` and `send` share.
#[derive(clap::Args, Clone)]
pub struct AudioArgs {
    /// The voice: a mono 16 kHz 16-bit WAV whose first sample is frame 1's
    /// (default: audio.wav beside the frames, else the voice of voice.salam
    /// there, when there is one), coded as Opus in 60 ms frames on the face's clock.
    #[arg(long, value_name = "WAV")]
    pub audio: Option<PathBuf>,
    /// Send no voice even when audio.wav is there.
    #[arg(long, conflicts_with = "audio")]
    pub no_audio: bool,
    /// Opus rate of the voice, kbit/s (VBR; silence is not sent).
    #[arg(long, default_value_t = f64::from(voice::DEFAULT_BITRATE) / 1000.0)]
    pub opus_kbps: f64,
}

impl AudioArgs {
    /// The WAV to send: --audio, else DIR/audio.wav when it exists (unless --no-audio).
    pub fn wav(&self, dir: Option<&Path>) -> Option<PathBuf> {
        if self.no_audio {
            return None;
        }
        self.audio.clone().or_else(|| dir.map(|d| d.join("audio.wav")).filter(|p| p.is_file()))
    }

    /// Where the voice comes from: [`AudioArgs::wav`], else DIR/voice.salam
    /// (a sequence's voice kept as a few kB of Opus instead of a WAV, as the
    /// bundled sample's is).
    pub fn source(&self, dir: Option<&Path>) -> Option<PathBuf> {
        self.wav(dir).or_else(|| dir.map(|d| d.join(VOICE_FILE)).filter(|p| !self.no_audio && p.is_file()))
    }

    /// The voice's samples ([`AudioArgs::source`]), or None.
    pub fn pcm(&self, dir: Option<&Path>) -> anyhow::Result<Option<Vec<i16>>> {
        self.source(dir).map(|p| voice_pcm(&p)).transpose()
    }

    /// The Opus rate in bit/s.
    pub fn bitrate(&self) -> i32 {
        (self.opus_kbps * 1000.0).round().clamp(500.0, 512_000.0) as i32
    }
}

/// The samples of a voice file: a WAV, or the voice in a `.salam` stream (decoded).
pub fn voice_pcm(p: &Path) -> anyhow::Result<Vec<i16>> {
    if !p.extension().is_some_and(|e| e.eq_ignore_ascii_case("salam")) {
        return Ok(voice::read_wav(p)?);
    }
    let bytes = std::fs::read(p).with_context(|| format!("{}: cannot read", p.display()))?;
    let packets = fap::container::read(&bytes).with_context(|| format!("{}", p.display()))?;
    let (fmt, audio) =
        voice::audio_of(&packets).with_context(|| format!("{}: no voice in it", p.display()))?;
    voice::decode_packets(&fmt, audio).with_context(|| format!("{}", p.display()))
}

/// A sequence's voice as Opus in a `.salam` stream, when it has no audio.wav.
pub const VOICE_FILE: &str = "voice.salam";

/// Frames to code, with what the header needs.
pub struct Input {
    /// The FCPs of every frame.
    pub frames: Vec<FcpSet>,
    /// Per-frame confidences (face-lost frames), if the file has them.
    pub confidence: Option<Vec<[f32; 29]>>,
    /// Frame rate.
    pub fps: f64,
    /// Source frame size (0 = unknown).
    pub width: u16,
    /// See `width`.
    pub height: u16,
    /// The sequence folder next to the file, if any (for the keyframe).
    pub seq_dir: Option<PathBuf>,
    /// Frame 1 as the tracker read it (a pipe cannot be read again for the keyframe).
    pub first: Option<sender::input::Frame>,
    /// Frame 1 in colour, when the input has colour: the keyframe's picture.
    pub first_colour: Option<image::RgbImage>,
}

fn meta(dir: &Path) -> Option<Value> {
    let t = std::fs::read_to_string(dir.join("meta.json")).ok()?;
    serde_json::from_str(&t).ok()
}

fn dims(meta: &Option<Value>) -> (u16, u16) {
    let g = |k: &str| meta.as_ref().and_then(|m| m.get(k)).and_then(Value::as_u64).unwrap_or(0);
    (g("width").min(u64::from(u16::MAX)) as u16, g("height").min(u64::from(u16::MAX)) as u16)
}

/// Reads a tracks file (fcp29) or a landmarks_ref.json (ibug68), with the
/// frame rate and size from the file or the folder's meta.json.
pub fn load_json(path: &Path, fps: Option<f64>) -> anyhow::Result<Input> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let v: Value = serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let m = meta(&dir);
    let meta_fps = m.as_ref().and_then(|m| m.get("fps")).and_then(Value::as_f64);
    let file_fps = v.get("fps").and_then(Value::as_f64);
    let (mut width, mut height) = dims(&m);
    let (frames, confidence) = match v.get("schema").and_then(Value::as_str) {
        Some("ibug68") => {
            let list = v.get("frames").and_then(Value::as_array).context("no \"frames\" list")?;
            let mut out: Vec<FcpSet> = Vec::with_capacity(list.len());
            let mut conf = Vec::with_capacity(list.len());
            for (k, f) in list.iter().enumerate() {
                if f.is_null() {
                    // No face in this frame: hold the last one and flag it lost.
                    let prev =
                        *out.last().with_context(|| format!("{}: frame 1 has no face", path.display()))?;
                    out.push(prev);
                    conf.push([0.0; 29]);
                    continue;
                }
                let pts: Vec<[f32; 2]> = serde_json::from_value(f.clone())
                    .with_context(|| format!("{}: frame {}: not a list of [x, y]", path.display(), k + 1))?;
                let lm: [[f32; 2]; 68] = pts.try_into().map_err(|p: Vec<_>| {
                    anyhow::anyhow!("{}: frame {}: {} landmarks, expected 68", path.display(), k + 1, p.len())
                })?;
                out.push(Schema::get().from_ibug68(&lm));
                conf.push([1.0; 29]);
            }
            let any_lost = conf.iter().any(|c| c[0] == 0.0);
            (out, any_lost.then_some(conf))
        }
        _ => {
            let t = fap::Tracks::from_json(&text).with_context(|| format!("{}", path.display()))?;
            if let Some((w, h)) = t.size {
                (width, height) = (w.min(u32::from(u16::MAX)) as u16, h.min(u32::from(u16::MAX)) as u16);
            }
            (t.frames, t.confidence)
        }
    };
    if frames.is_empty() {
        bail!("{}: no frames", path.display());
    }
    let fps = fps.or(file_fps).or(meta_fps).unwrap_or(25.0);
    let seq_dir = dir.join("frames").is_dir().then_some(dir);
    Ok(Input { frames, confidence, fps, width, height, seq_dir, first: None, first_colour: None })
}

/// Tracks `seq`, opening it once: stdin cannot be opened again, so frame 1
/// comes back for the keyframe. A cut-off input keeps the frames before the cut.
fn track(seq: &Path, opts: &sender::TrackOptions) -> anyhow::Result<Input> {
    let src = sender::input::FrameSource::open(seq)?;
    let (width, height) = (src.width().min(65535) as u16, src.height().min(65535) as u16);
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("tracking {bar:40} {pos}/{len} frames {per_sec} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let t = sender::track_source(src, seq, opts, &mut |done, total| {
        if total > 0 && bar.length() != Some(total as u64) {
            bar.set_length(total as u64);
        }
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    if let Some(sender::Stopped::Input(e)) = &t.stopped {
        tracing::warn!("{e}; coding the {} frames before it", t.tracks.frames.len());
    }
    Ok(Input {
        frames: t.tracks.frames,
        confidence: t.tracks.confidence,
        fps: t.tracks.fps,
        width,
        height,
        seq_dir: Some(seq.into()),
        first: Some(t.first),
        first_colour: t.first_colour,
    })
}

/// The keyframe blob: the neutral frame (IMAGE, or frame 1 of the
/// sequence, in colour when it has colour) as a JPEG within the budget.
fn keyframe_blob(image: Option<&Path>, input: &Input) -> anyhow::Result<Vec<u8>> {
    let neutral = &input.frames[0];
    let img = match (image, &input.first_colour, &input.first, input.seq_dir.as_deref()) {
        (Some(p), ..) => image::open(p).with_context(|| format!("{}: cannot read image", p.display()))?,
        (None, Some(rgb), ..) => image::DynamicImage::ImageRgb8(rgb.clone()),
        (None, None, Some(f), _) => frame_image(f)?,
        (None, None, None, Some(seq)) => {
            let mut src = sender::input::FrameSource::open(seq)?;
            let f =
                src.next().with_context(|| format!("{}: no frames for the keyframe", seq.display()))??;
            match src.first_colour() {
                Some(rgb) => image::DynamicImage::ImageRgb8(rgb),
                None => frame_image(&f)?,
            }
        }
        (None, None, None, None) => {
            bail!("--keyframe without IMAGE needs a sequence (or tracks next to frames/)")
        }
    };
    Ok(sender::keyframe::keyframe(&img, neutral, sender::keyframe::KEYFRAME_BUDGET)?.encode())
}

/// A grey tracker frame as an image (for [`sender::keyframe::keyframe`]
/// when the input has no colour).
pub fn frame_image(f: &sender::input::Frame) -> anyhow::Result<image::DynamicImage> {
    let px: Vec<u8> = f.data.iter().map(|v| v.round().clamp(0.0, 255.0) as u8).collect();
    let g = image::GrayImage::from_raw(f.width as u32, f.height as u32, px)
        .context("keyframe: frame size mismatch")?;
    Ok(image::DynamicImage::ImageLuma8(g))
}

/// Runs `salam encode`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let is_seq = args.input.is_dir()
        || args.input.as_os_str() == "-"
        || args.input.extension().is_some_and(|e| e.eq_ignore_ascii_case("y4m"));
    if !is_seq && (args.init.is_some() || args.face.is_some()) {
        bail!("--init and --face need a sequence to track; {} is a tracks file", args.input.display());
    }
    let opts = sender::TrackOptions {
        fps: args.fps,
        live: args.live,
        init: args.init.clone(),
        face: args.face,
        ..Default::default()
    };
    let input = if is_seq { track(&args.input, &opts)? } else { load_json(&args.input, args.fps)? };
    let keyframe = match &args.keyframe {
        None => None,
        Some(img) => Some(keyframe_blob(img.as_deref(), &input)?),
    };
    let key_bytes = keyframe.as_ref().map_or(0, Vec::len);
    let params = Params {
        qscale: args.qscale,
        keyint: args.keyint,
        frames_per_packet: args.frames_per_packet.unwrap_or(if args.live {
            1
        } else {
            fap::packet::MAX_FRAMES
        }),
        ..Params::default()
    };
    let size = (input.width, input.height);
    let conf = input.confidence.as_deref();
    let planner = match (args.live, args.latency_frames) {
        (false, _) => Planner::File,
        (true, Some(n)) => Planner::Lag(n),
        (true, None) => Planner::live(input.fps),
    };
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_message(format!("encoding {} frames", input.frames.len()));
    let blob = keyframe.clone();
    let (packets, stats) =
        fap::clip::encode_clip(&params, &input.frames, conf, input.fps, size, keyframe, planner);
    let (packets, patch_stats) = match (&blob, args.patches) {
        (Some(blob), true) => {
            let p = sender::patches::Params {
                threshold: args.patch_threshold,
                bytes_per_s: args.patch_bytes_per_s,
                mouth_side: args.patch_side,
                ..Default::default()
            };
            let seq = input.seq_dir.as_deref().context("--patches needs the sequence's frames (a folder)")?;
            let (packets, s) = sender::patches::for_clip(packets, blob, seq, p)?;
            (packets, Some(s))
        }
        _ => (packets, None),
    };
    let dir = if is_seq { Some(args.input.clone()) } else { args.input.parent().map(Path::to_path_buf) };
    let wav = args.audio.source(dir.as_deref().filter(|d| d.is_dir()));
    let (packets, audio) = match &wav {
        Some(w) => {
            let a = voice::encode_pcm(&voice_pcm(w)?, args.audio.bitrate())?;
            let stats = (a.len(), a.iter().map(|p| p.data.len()).sum::<usize>());
            (voice::interleave(packets, a, voice::format()), Some(stats))
        }
        None => (packets, None),
    };
    let file = fap::container::write(&packets);
    std::fs::write(&args.out, &file).with_context(|| format!("{}: cannot write", args.out.display()))?;
    // Decode what we wrote: the error is what a receiver will see.
    let back = fap::container::read(&file).context("re-reading our own output")?;
    let (_, decoded) = decode_packets(&back).context("decoding our own output")?;
    bar.finish_and_clear();
    let dec_fcps: Vec<FcpSet> = decoded.iter().map(|d| d.fcps).collect();
    let err = coding_error(&input.frames, &dec_fcps);
    let n = input.frames.len() as f64;
    let dur = n / input.fps;
    let kbps = |bytes: f64| bytes * 8.0 / dur / 1000.0;
    let payload_bits = stats.payload_bytes * 8;
    let header_bytes = packets.first().map_or(0, |p| p.encode().len()) as f64;
    let file_bits = file.len() as f64 * 8.0;
    let file_bits_no_key = (file.len() as f64 - key_bytes as f64) * 8.0;
    // Wire rate at 1 and at K frames per packet (and 5 for comparison).
    let mut wire = vec![];
    let mut ks = vec![1u8, 5, params.frames_per_packet.max(1)];
    ks.sort_unstable();
    ks.dedup();
    for k in ks {
        let p = Params { frames_per_packet: k, ..params.clone() };
        let (_, s) = fap::clip::encode_clip(&p, &input.frames, conf, input.fps, size, None, planner);
        let bytes = (s.packet_bytes + WIRE_OVERHEAD_BYTES * (s.packets + s.keepalives)) as f64;
        wire.push(
            json!({"frames_per_packet": k, "packets": s.packets, "envelope_kbps": kbps(s.packet_bytes as f64),
            "wire_kbps": kbps(bytes), "payload_kbps": kbps(s.payload_bytes as f64)}),
        );
    }
    let hdr = &packets[0];
    let codec = match hdr {
        Packet::Header(h) => fap::codec::CodecHeader::from_stream(h).ok(),
        _ => None,
    };
    let mut per_fap = vec![];
    if let Some(c) = &codec {
        for (k, ch) in c.channels.iter().enumerate() {
            let bits = stats.costs.channel.get(k).copied().unwrap_or(0.0);
            let name = fap::faps::channel(ch.fap).map_or("?", |c| c.name);
            let unit = fap::faps::channel(ch.fap).map_or(fap::faps::Unit::Au, |c| c.unit);
            let step_pct = (unit != fap::faps::Unit::Au).then(|| {
                100.0 * f64::from(ch.step) * c.model.fapu.px_per_unit(unit) / f64::from(iod(&input.frames[0]))
            });
            per_fap.push(json!({"fap": ch.fap, "name": name, "step": ch.step, "step_pct_iod": step_pct,
                "bits": bits, "bps": bits / dur}));
        }
        per_fap.push(
            json!({"fap": 0, "name": "(flags)", "bits": stats.costs.flags, "bps": stats.costs.flags / dur}),
        );
    }
    let wire_k = wire.iter().find(|w| w["frames_per_packet"] == json!(params.frames_per_packet)).cloned();
    let report = json!({
        "input": args.input.display().to_string(),
        "out": args.out.display().to_string(),
        "frames": input.frames.len(), "fps": input.fps, "duration_s": dur,
        "qscale": params.qscale, "keyint": params.keyint, "frames_per_packet": params.frames_per_packet,
        "encoder": if args.live { "live" } else { "look-ahead" },
        "intra_frames": stats.intra_frames, "packets": stats.packets,
        "payload_bits": payload_bits, "payload_kbps": kbps(stats.payload_bytes as f64),
        "patches": patch_stats.as_ref().map(|p| json!({"mouth": p.patches[0], "right_eye": p.patches[1],
            "left_eye": p.patches[2], "bytes": p.bytes, "kbps": kbps(p.bytes as f64),
            "payload_and_patches_kbps": kbps((stats.payload_bytes + p.bytes as u64) as f64),
            "mean_region_error": p.error_sum.map(|e| e / p.frames.max(1) as f64)})),
        "payload_bits_per_frame": payload_bits as f64 / n,
        "header_bytes": header_bytes, "keyframe_bytes": key_bytes,
        "file_bytes": file.len(), "file_kbps": file_bits / dur / 1000.0,
        "file_kbps_without_keyframe": file_bits_no_key / dur / 1000.0,
        "wire_kbps": wire_k.as_ref().map(|w| w["wire_kbps"].clone()),
        "wire": wire,
        "error_tracked_mean_pct_iod": err[0], "error_tracked_max_pct_iod": err[1],
        "error_all_mean_pct_iod": err[2], "error_all_max_pct_iod": err[3],
        "per_fap": per_fap,
        "audio": wav.as_ref().map(|w| json!({"wav": w.display().to_string(), "opus_kbps": args.audio.opus_kbps,
            "packets": audio.map_or(0, |a| a.0), "opus_bytes": audio.map_or(0, |a| a.1),
            "opus_payload_kbps": kbps(audio.map_or(0, |a| a.1) as f64)})),
    });
    if args.json {
        println!("{report}");
        return Ok(());
    }
    println!(
        "{} frames at {:.2} fps ({:.2} s), qscale {}, keyint {}, {} frame(s)/packet, {} encoder -> {}",
        input.frames.len(),
        input.fps,
        dur,
        params.qscale,
        params.keyint,
        params.frames_per_packet,
        if args.live { "live" } else { "look-ahead" },
        args.out.display()
    );
    println!(
        "payload {} bits ({:.1} bit/frame) = {:.3} kbit/s; .salam file {} B = {:.3} kbit/s (header {} B, keyframe {} B)",
        payload_bits,
        payload_bits as f64 / n,
        kbps(stats.payload_bytes as f64),
        file.len(),
        file_bits / dur / 1000.0,
        header_bytes,
        key_bytes
    );
    if let Some(p) = &patch_stats {
        println!(
            "patches: {} mouth, {} right eye, {} left eye, {} B = {:.3} kbit/s; payload + patches {:.3} kbit/s",
            p.patches[0],
            p.patches[1],
            p.patches[2],
            p.bytes,
            kbps(p.bytes as f64),
            kbps((stats.payload_bytes + p.bytes as u64) as f64)
        );
    }
    if let (Some(w), Some((n, b))) = (&wav, audio) {
        println!(
            "voice {}: {n} Opus packets of 60 ms, {b} B = {:.3} kbit/s (silence not sent) + {:.3} kbit/s of audio envelope",
            w.display(),
            kbps(b as f64),
            kbps(3.0 * n as f64)
        );
    }
    for w in &report["wire"].as_array().cloned().unwrap_or_default() {
        println!(
            "  {:>3} frame(s)/packet: {:>5} packets, envelope {:.3} kbit/s, wire (+{WIRE_OVERHEAD_BYTES} B/packet) {:.3} kbit/s",
            w["frames_per_packet"],
            w["packets"],
            w["envelope_kbps"].as_f64().unwrap_or(0.0),
            w["wire_kbps"].as_f64().unwrap_or(0.0)
        );
    }
    println!(
        "coding error (% IOD): tracked points mean {:.3} max {:.3}; all 29 points mean {:.3} max {:.3}",
        err[0], err[1], err[2], err[3]
    );
    println!("{:>4}  {:<24} {:>6} {:>9} {:>10} {:>8}", "FAP", "name", "step", "step%IOD", "bits", "bit/s");
    for f in &per_fap {
        println!(
            "{:>4}  {:<24} {:>6} {:>9} {:>10.1} {:>8.1}",
            f["fap"],
            f["name"].as_str().unwrap_or(""),
            f.get("step").map_or(String::new(), |s| s.to_string()),
            f.get("step_pct_iod").and_then(Value::as_f64).map_or(String::new(), |s| format!("{s:.2}")),
            f["bits"].as_f64().unwrap_or(0.0),
            f["bps"].as_f64().unwrap_or(0.0)
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> PathBuf {
        PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/sample/speech_salam/fcp_gt.json"))
    }

    #[test]
    fn encode_decode_export_round_trip_on_the_sample() {
        let dir = std::env::temp_dir().join(format!("salam-encode-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("s.salam");
        run(Args {
            input: sample(),
            out: out.clone(),
            qscale: Params::default().qscale,
            keyint: 30,
            frames_per_packet: Some(3),
            keyframe: None,
            fps: None,
            init: None,
            face: None,
            json: true,
            live: false,
            latency_frames: None,
            patches: false,
            patch_threshold: 6.0,
            patch_bytes_per_s: 110.0,
            patch_side: 40,
            audio: AudioArgs { audio: None, no_audio: true, opus_kbps: 8.0 },
        })
        .unwrap();
        let decoded = dir.join("d.json");
        super::super::decode::run(
            clap::Parser::try_parse_from([
                "decode",
                out.to_str().unwrap(),
                "--out",
                decoded.to_str().unwrap(),
            ])
            .map(|w: Wrap<super::super::decode::Args>| w.args)
            .unwrap(),
        )
        .unwrap();
        let input = fap::Tracks::from_json(&std::fs::read_to_string(sample()).unwrap()).unwrap();
        let back = fap::Tracks::from_json(&std::fs::read_to_string(&decoded).unwrap()).unwrap();
        assert_eq!(back.frames.len(), input.frames.len());
        let e = coding_error(&input.frames, &back.frames);
        assert!(e[0] < 1.0 && e[1] < 3.0, "{e:?}");
        let fapf = dir.join("s.fap");
        super::super::export_fap::run(
            clap::Parser::try_parse_from(["x", out.to_str().unwrap(), "--out", fapf.to_str().unwrap()])
                .map(|w: Wrap<super::super::export_fap::Args>| w.args)
                .unwrap(),
        )
        .unwrap();
        let f = fap::fapfile::parse(&std::fs::read_to_string(&fapf).unwrap()).unwrap();
        assert_eq!(f.frames.len(), 90);
        // A corrupted file is one line naming the offset.
        let mut bytes = std::fs::read(&out).unwrap();
        bytes.truncate(bytes.len() - 2); // inside the 3-byte End packet
        std::fs::write(&out, &bytes).unwrap();
        let err = format!("{:#}", super::super::decode::load(&out).unwrap_err());
        assert!(err.contains("byte ") && !err.contains('\n'), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }

    /// Lets a test parse a subcommand's `Args` alone.
    #[derive(clap::Parser)]
    struct Wrap<T: clap::Args> {
        #[command(flatten)]
        args: T,
    }
}
