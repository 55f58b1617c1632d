//! `salam decode`: a `.salam` stream back to FCP positions (tracks layout).

use anyhow::Context;
use fap::codec::{DecodedFrame, decode_packets};
use fap::packet::StreamHeader;
use std::path::{Path, PathBuf};

/// Decode a .salam stream to FCP positions per frame (the tracks.json layout).
#[derive(clap::Args)]
pub struct Args {
    /// Input .salam file.
    input: PathBuf,
    /// Output decoded.json.
    #[arg(long)]
    out: PathBuf,
    /// Also write the stream's decoded voice here (mono 16-bit WAV; sample 0
    /// is frame 0's time, silence where nothing was sent).
    #[arg(long, value_name = "WAV")]
    voice: Option<PathBuf>,
    /// Decode the voice at this rate instead of the stream's (8000, 12000,
    /// 16000, 24000, 48000): browsers decode Opus at 48000.
    #[arg(long, requires = "voice")]
    voice_rate: Option<u32>,
}

/// Decodes the voice of a stream's packets and writes it as a WAV; the
/// number of samples and audio packets. An error if the stream has no voice.
pub fn write_voice(
    packets: &[fap::packet::Packet],
    out: &Path,
    rate: Option<u32>,
) -> anyhow::Result<(usize, usize, u32)> {
    let (f, audio) = voice::audio_of(packets).context("the stream carries no voice")?;
    let rate = rate.unwrap_or(f.sample_rate);
    let pcm = voice::decode_packets_at(&f, rate, audio.iter().copied())?;
    voice::write_wav(out, &pcm, rate).with_context(|| format!("{}: cannot write", out.display()))?;
    Ok((pcm.len(), audio.len(), rate))
}

/// Reads and decodes a whole `.salam` file; errors name the file (and the
/// byte offset or packet).
pub fn load(path: &Path) -> anyhow::Result<(StreamHeader, Vec<DecodedFrame>)> {
    let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let packets = fap::container::read(&bytes).with_context(|| format!("{}", path.display()))?;
    decode_packets(&packets).with_context(|| format!("{}", path.display()))
}

/// Runs `salam decode`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_message(format!("decoding {}", args.input.display()));
    let (h, frames) = load(&args.input)?;
    let any_lost = frames.iter().any(|f| f.face_lost);
    let tracks = fap::Tracks {
        fps: f64::from(h.fps),
        frames: frames.iter().map(|f| f.fcps).collect(),
        confidence: any_lost
            .then(|| frames.iter().map(|f| [if f.face_lost { 0.0 } else { 1.0 }; fap::NUM_FCP]).collect()),
        size: (h.width > 0 && h.height > 0).then(|| (u32::from(h.width), u32::from(h.height))),
    };
    std::fs::write(&args.out, tracks.to_json())
        .with_context(|| format!("{}: cannot write", args.out.display()))?;
    bar.finish_and_clear();
    eprintln!("decoded {} frames -> {}", frames.len(), args.out.display());
    if let Some(w) = &args.voice {
        let bytes = std::fs::read(&args.input)?;
        let packets = fap::container::read(&bytes)?;
        let (n, k, rate) =
            write_voice(&packets, w, args.voice_rate).with_context(|| format!("{}", args.input.display()))?;
        eprintln!(
            "decoded the voice: {k} packets, {:.2} s at {rate} Hz -> {}",
            n as f64 / f64::from(rate),
            w.display()
        );
    }
    Ok(())
}
