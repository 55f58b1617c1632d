//! `salam bench relay` (not built yet: its issue owns this file).

/// Arguments of `salam bench relay`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam bench relay`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam bench relay` is not implemented yet")
}
