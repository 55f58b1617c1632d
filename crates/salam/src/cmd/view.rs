//! `salam view` (not built yet: its issue owns this file).

/// Arguments of `salam view`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam view`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam view` is not implemented yet")
}
