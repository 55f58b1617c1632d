//! `salam render` (not built yet: its issue owns this file).

/// Arguments of `salam render`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam render`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam render` is not implemented yet")
}
