//! `salam serve` (not built yet: its issue owns this file).

/// Arguments of `salam serve`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam serve`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam serve` is not implemented yet")
}
