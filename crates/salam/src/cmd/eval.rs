//! `salam eval` (not built yet: its issue owns this file).

/// Arguments of `salam eval`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam eval`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam eval` is not implemented yet")
}
