//! `salam token` (not built yet: its issue owns this file).

/// Arguments of `salam token`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam token`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam token` is not implemented yet")
}
