//! `salam send` (not built yet: its issue owns this file).

/// Arguments of `salam send`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam send`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam send` is not implemented yet")
}
