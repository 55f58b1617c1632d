//! `salam export-fap`: a `.salam` stream as an MPEG-4 ASCII `.fap` file.

use anyhow::Context;
use std::path::PathBuf;

/// Export a .salam stream as an MPEG-4 ASCII .fap file (version 2.1; the
/// portable profile Xface/Greta-style players read: no comments, no
/// viseme/expression, the same mask on every frame; FAPs 3–7, 12, 13, 15,
/// 19–22, 31–38, 48–54, 59, 60 in FAPU / 1e-5 rad).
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

/// Runs `salam export-fap`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.set_message(format!("exporting {}", args.input.display()));
    let (h, frames) = super::decode::load(&args.input)?;
    let name = args.name.clone().unwrap_or_else(|| {
        args.input.file_stem().map_or("salam".into(), |s| s.to_string_lossy().into_owned())
    });
    let file = fap::fapfile::from_decoded(&frames, &name, h.fps);
    std::fs::write(&args.out, fap::fapfile::write(&file))
        .with_context(|| format!("{}: cannot write", args.out.display()))?;
    bar.finish_and_clear();
    eprintln!("exported {} frames -> {}", frames.len(), args.out.display());
    Ok(())
}
