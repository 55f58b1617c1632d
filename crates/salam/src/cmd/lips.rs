//! `salam lips` (not built yet: its issue owns this file).

/// Arguments of `salam lips`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam lips`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam lips` is not implemented yet")
}
