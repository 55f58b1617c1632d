//! `salam`: the one user-facing binary. Each subcommand lives in its own
//! module under `cmd/`; this file only parses the command line and reports
//! errors as one line with a non-zero exit.

mod cmd;
mod eval;

use clap::{Parser, Subcommand};

/// Low-bandwidth talking-head calls: track FCPs, code FAPs, relay, animate.
#[derive(Parser)]
#[command(name = "salam", version, about, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The commands in the order a call uses them: `init` finds the face,
/// `track` follows it, `encode` codes it, `serve`/`send`/`view` carry it
/// (`call` is send and the page at once),
/// `render` draws it; the tools and measurements come after.
#[derive(Subcommand)]
enum Command {
    /// Find the face and write its 29 FCPs (face.json); --edit to check and drag them.
    Init(cmd::init::Args),
    /// Track the 29 FCPs through a frame sequence and write tracks.json.
    Track(cmd::track::Args),
    /// Track (or read tracks) and code them into a .salam stream.
    Encode(cmd::encode::Args),
    /// Run the websocket relay server.
    Serve(cmd::serve::Args),
    /// Publish a sequence or a recorded .salam stream to a room.
    Send(cmd::send::Args),
    /// View every stream of a room.
    View(cmd::view::Args),
    /// Join a room with your camera and microphone; prints the page with everyone else.
    Call(cmd::call::Args),
    /// Render the animated face model to frames.
    Render(cmd::render::Args),
    /// Decode a .salam stream back to FCP positions (tracks layout).
    Decode(cmd::decode::Args),
    /// Export a .salam stream as an MPEG-4 ASCII .fap file.
    ExportFap(cmd::export_fap::Args),
    /// Mint a signed room token from SALAM_SECRET.
    Token(cmd::token::Args),
    /// The whole call on the bundled sample, no flags needed.
    Demo(cmd::demo::Args),
    /// Measure tracking, coding and rendering over a data folder.
    Eval(cmd::eval::Args),
    /// Benchmarks that need more than criterion (e.g. the relay under load).
    Bench(cmd::bench::Args),
    /// Automatic-initialisation accuracy over the data folder (tuning split).
    InitEval(cmd::init_eval::Args),
    /// Train the tracker's learned correction and report it on held-out clips.
    TrackTrain(cmd::track_train::Args),
    /// The face model's posed meshes as JSON (the browser model's conformance data).
    Mesh(cmd::mesh::Args),
    /// Plot mouth width and opening over time (the paper's Fig. 8).
    Lips(cmd::lips::Args),
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("SALAM_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        // Colour codes only where a person reads them, not in files and pipes.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let cli = Cli::try_parse().unwrap_or_else(|e| usage_error(&e));
    if let Err(e) = dispatch(cli.command) {
        eprintln!("salam: {}", one_line(&e));
        std::process::exit(1);
    }
}

/// A command-line mistake as one line plus clap's `--help` hint (clap
/// itself prints the usage block too, which buries the one line that
/// matters); help and version requests print as clap has them.
fn usage_error(e: &clap::Error) -> ! {
    use clap::error::ErrorKind;
    if matches!(
        e.kind(),
        ErrorKind::DisplayHelp
            | ErrorKind::DisplayVersion
            | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
    ) {
        e.exit();
    }
    let (line, hint) = usage_lines(&e.render().to_string());
    eprintln!("salam: {line}");
    eprintln!("{hint}");
    std::process::exit(2);
}

/// The message and the hint of a rendered clap error.
fn usage_lines(rendered: &str) -> (String, String) {
    let mut lines = rendered.lines().map(str::trim).filter(|l| !l.is_empty());
    let first = lines.next().unwrap_or("bad command line");
    let line = first.strip_prefix("error:").unwrap_or(first).trim().to_string();
    let hint = rendered
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| l.contains("--help"))
        .unwrap_or("For more information, try '--help'.")
        .to_string();
    (line, hint)
}

/// The chain of causes on one line, as users paste it into issues. Causes
/// whose text the line already holds are skipped: many error types print
/// their source inside their own message too.
fn one_line(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// Runs `salam ARGS…` in-process, exactly as the command line would; the demo
/// is built from the same commands a user types.
pub(crate) fn run_command<I, S>(args: I) -> anyhow::Result<()>
where
    I: IntoIterator<Item = S>,
    S: Into<std::ffi::OsString> + Clone,
{
    let argv = std::iter::once(std::ffi::OsString::from("salam")).chain(args.into_iter().map(Into::into));
    dispatch(Cli::try_parse_from(argv)?.command)
}

fn dispatch(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Track(a) => cmd::track::run(a),
        Command::Encode(a) => cmd::encode::run(a),
        Command::Decode(a) => cmd::decode::run(a),
        Command::Mesh(a) => cmd::mesh::run(a),
        Command::ExportFap(a) => cmd::export_fap::run(a),
        Command::Render(a) => cmd::render::run(a),
        Command::Lips(a) => cmd::lips::run(a),
        Command::Serve(a) => cmd::serve::run(a),
        Command::Send(a) => cmd::send::run(a),
        Command::View(a) => cmd::view::run(a),
        Command::Call(a) => cmd::call::run(a),
        Command::Token(a) => cmd::token::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Init(a) => cmd::init::run(a),
        Command::InitEval(a) => cmd::init_eval::run(a),
        Command::TrackTrain(a) => cmd::track_train::run(a),
    }
}

#[cfg(test)]
mod tests {
    use super::one_line;

    #[test]
    fn error_line_skips_causes_already_printed() {
        let io = std::io::Error::new(std::io::ErrorKind::ConnectionRefused, "Connection refused");
        let e = anyhow::Error::new(io).context("IO error: Connection refused").context("websocket");
        assert_eq!(one_line(&e), "websocket: IO error: Connection refused");
        let e = anyhow::anyhow!("byte 9: truncated").context("clip.salam");
        assert_eq!(one_line(&e), "clip.salam: byte 9: truncated");
    }
}
