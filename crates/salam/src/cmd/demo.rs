//! `salam demo` (not built yet: its issue owns this file).

/// Arguments of `salam demo`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam demo`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam demo` is not implemented yet")
}
