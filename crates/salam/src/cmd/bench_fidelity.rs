//! `salam bench fidelity` (not built yet: its issue owns this file).

/// Arguments of `salam bench fidelity`.
#[derive(clap::Args)]
pub struct Args {}

/// Runs `salam bench fidelity`.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`salam bench fidelity` is not implemented yet")
}
