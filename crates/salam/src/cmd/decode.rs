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
    Ok(())
}
