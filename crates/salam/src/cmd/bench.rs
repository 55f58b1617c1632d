//! `salam bench`: benchmarks that need more than criterion — whole systems
//! (a relay under load) or whole pipelines against external baselines.

use clap::Subcommand;

/// Arguments of `salam bench`.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// Start a relay and simulated publishers/viewers on loopback; print throughput, latency, drops, RSS.
    Relay(super::bench_relay::Args),
    /// Texture-mode fidelity (PSNR/SSIM) of rendered frames, and the H.264 bitrate needed to match it.
    Fidelity(super::bench_fidelity::Args),
    /// Payload, envelope, file and wire kbit/s per clip: file and live encoders, look-ahead and --max-delay tables.
    Wire(super::bench_wire::Args),
    /// Lip sync: lag of mouth opening against voice energy, on the source and after coding, per clip with speech.
    Lipsync(super::bench_lipsync::Args),
}

/// Runs `salam bench`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Relay(a) => super::bench_relay::run(a),
        What::Fidelity(a) => super::bench_fidelity::run(a),
        What::Wire(a) => super::bench_wire::run(a),
        What::Lipsync(a) => super::bench_lipsync::run(a),
    }
}
