//! `salam export-fap`: a `.salam` stream as an MPEG-4 ASCII `.fap` file.

use anyhow::Context;
use fap::codec::DecodedFrame;
use fap::fapfile::{FapFile, FapFileFrame, NUM_FAPS};
use fap::faps::{CHANNELS, DERIVED, channel};
use std::path::PathBuf;

/// Export a .salam stream as an MPEG-4 ASCII .fap file (version 2.1; the
/// portable profile Xface/Greta-style players read: no comments, no
/// viseme/expression, the same mask on every frame).
#[derive(clap::Args)]
pub struct Args {
    /// Input .salam file.
    input: PathBuf,
    /// Output .fap file.
    #[arg(long)]
    out: PathBuf,
    /// Name token in the header (default: the input's file stem).
    #[arg(long)]
    name: Option<String>,
}

/// The `.fap` frames for decoded frames: every MPEG-4 FAP we code or derive,
/// clamped to its codable range at fap_quant 1 (I range × QP).
pub fn fap_frames(frames: &[DecodedFrame]) -> Vec<FapFileFrame> {
    let mut mask = [false; NUM_FAPS];
    for f in CHANNELS.iter().map(|c| c.fap).chain(DERIVED) {
        if (1..=NUM_FAPS as u8).contains(&f) {
            mask[usize::from(f) - 1] = true;
        }
    }
    frames
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let mut values = [0i32; NUM_FAPS];
            for (k, v) in values.iter_mut().enumerate() {
                if mask[k] {
                    let fap = (k + 1) as u8;
                    // Derived FAPs share their twin's range (open_jaw: the lower lip's).
                    let lim = channel(fap).map_or(1860 * 4, |c| i32::from(c.irange) * i32::from(c.qp));
                    *v = d.faps.get(fap).clamp(-lim, lim);
                }
            }
            FapFileFrame { frame_no: i as u32, mask, values }
        })
        .collect()
}

/// Runs `salam export-fap`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (h, frames) = super::decode::load(&args.input)?;
    let name = args.name.clone().unwrap_or_else(|| {
        args.input.file_stem().map_or("salam".into(), |s| s.to_string_lossy().into_owned())
    });
    let file = FapFile {
        version: "2.1".into(),
        name,
        fps: h.fps.round().max(1.0) as u32,
        frames: fap_frames(&frames),
    };
    std::fs::write(&args.out, fap::fapfile::write(&file))
        .with_context(|| format!("{}: cannot write", args.out.display()))?;
    eprintln!("exported {} frames -> {}", frames.len(), args.out.display());
    Ok(())
}
