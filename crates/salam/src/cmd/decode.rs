//! `salam decode` (not built yet: its issue owns this file).

/// Arguments of `salam decode`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam decode`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam decode` is not implemented yet")
}
