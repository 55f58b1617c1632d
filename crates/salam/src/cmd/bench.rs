//! `salam bench` (not built yet: its issue owns this file).

/// Arguments of `salam bench`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam bench`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam bench` is not implemented yet")
}
