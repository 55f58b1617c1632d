//! `salam encode` (not built yet: its issue owns this file).

/// Arguments of `salam encode`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam encode`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam encode` is not implemented yet")
}
