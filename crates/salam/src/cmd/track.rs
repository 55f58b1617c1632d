//! `salam track` (not built yet: its issue owns this file).

/// Arguments of `salam track`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam track`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam track` is not implemented yet")
}
