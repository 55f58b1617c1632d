//! `salam export-fap` (not built yet: its issue owns this file).

/// Arguments of `salam export-fap`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam export-fap`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam export-fap` is not implemented yet")
}
