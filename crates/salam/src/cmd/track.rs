//! `salam track`: follow the 29 FCPs through a sequence and write tracks.json.

use anyhow::Context;
use std::path::PathBuf;

/// Shown under `salam track --help`.
const AFTER_HELP: &str = "\
SEQ is a sequence folder (frames/ + fcp_init.json), a folder of PNG/JPEG frames
(sorted by name; 8/16-bit, gray or colour), a .y4m file, or - for y4m on stdin.
A live camera is a pipeline:

  ffmpeg -f v4l2 -i /dev/video0 -f yuv4mpegpipe -pix_fmt yuv420p - \\
    | salam track - --init face.json --out t.json

The frame rate comes from the y4m header or meta.json, else --fps.
When SEQ has fcp_gt.json or landmarks_ref.json, the accuracy is printed:
NME = error / inter-ocular distance (points 9-27), %, over the 13 tracked
points and frames 2..N; failures = frames with a point over 10 %.";

/// Arguments of `salam track`; the input forms and the live pipeline are
/// spelled out in `--help` (AFTER_HELP) because users look there first.
#[derive(clap::Args)]
#[command(after_help = AFTER_HELP)]
pub struct Args {
    /// Sequence folder, frame folder, .y4m file, or - for y4m on stdin.
    seq: PathBuf,
    /// Initial FCPs: fcp_init.json (fcp29), an iBUG-68 .pts, or a 68-point JSON
    /// (landmarks_ref.json: its first frame), or `auto` to find the face.
    /// Default: SEQ/fcp_init.json when it exists, else `auto`.
    #[arg(long)]
    init: Option<PathBuf>,
    /// Which face `auto` takes when the frame has several (1 = leftmost).
    #[arg(long)]
    face: Option<usize>,
    /// When the face is lost for a while, hold the points and find the face
    /// again (as `salam send` always does).
    #[arg(long)]
    reinit: bool,
    /// paper = the seed paper's integer cross-correlation (baseline);
    /// default = frame-1 templates, head transform, priors, sub-pixel ZNCC.
    #[arg(long, value_enum, default_value = "default")]
    method: MethodArg,
    /// Frame rate when neither the y4m header nor meta.json gives one (default 25).
    #[arg(long)]
    fps: Option<f64>,
    /// Output tracks file (the fcp_gt.json layout plus a "confidence" array).
    #[arg(long)]
    out: PathBuf,
    /// Tuning of the default tracker as JSON, e.g. '{"prior":0.2}' (for experiments).
    #[arg(long, hide = true)]
    params: Option<String>,
    /// Do not print the accuracy even when a reference exists.
    #[arg(long)]
    no_score: bool,
    /// Track as a live call does (`salam send`): frame by frame, without
    /// the zero-phase smoothing a whole file gets.
    #[arg(long)]
    live: bool,
}

/// A flag that the first Ctrl-C sets, so tracking stops after the frame in
/// hand and what was tracked is written; a second Ctrl-C exits at once
/// (130, as the shell's default would).
pub fn stop_on_ctrl_c() -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let set = flag.clone();
    let rt = tokio::runtime::Builder::new_current_thread().enable_io().build();
    match rt {
        Ok(rt) => {
            // The handler is installed before tracking starts, not when the thread gets to it.
            let (ready_tx, ready) = std::sync::mpsc::sync_channel::<()>(1);
            std::thread::spawn(move || {
                rt.block_on(async move {
                    let mut sig =
                        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::interrupt()) {
                            Ok(s) => s,
                            Err(e) => {
                                tracing::debug!("no Ctrl-C handler: {e}");
                                let _ = ready_tx.send(());
                                return;
                            }
                        };
                    let _ = ready_tx.send(());
                    sig.recv().await;
                    set.store(true, std::sync::atomic::Ordering::Relaxed);
                    sig.recv().await;
                    std::process::exit(130);
                })
            });
            let _ = ready.recv();
        }
        Err(e) => tracing::debug!("no Ctrl-C handler: {e}"),
    }
    flag
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Paper,
    Default,
}

/// Runs `salam track`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let params = match &args.params {
        Some(s) => Some(serde_json::from_str::<sender::Params>(s).context("--params")?),
        None => None,
    };
    let opts = sender::TrackOptions {
        init: args.init.clone(),
        face: args.face,
        reinit: args.reinit,
        method: match args.method {
            MethodArg::Paper => sender::Method::Paper,
            MethodArg::Default => sender::Method::Default,
        },
        fps: args.fps,
        params,
        live: args.live,
        max_frames: None,
        stop: Some(stop_on_ctrl_c()),
    };
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(
        indicatif::ProgressStyle::with_template("tracking {bar:40} {pos}/{len} frames {per_sec} {elapsed}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let start = std::time::Instant::now();
    let src = sender::input::FrameSource::open(&args.seq)?;
    let tracked = sender::track_source(src, &args.seq, &opts, &mut |done, total| {
        if total > 0 && bar.length() != Some(total as u64) {
            bar.set_length(total as u64);
        } else if total == 0 && done == 1 {
            // A live stream has no known length: count frames instead.
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "tracking {spinner} {pos} frames {per_sec} {elapsed}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_spinner()),
            );
        }
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let tracks = tracked.tracks;
    let secs = start.elapsed().as_secs_f64();
    std::fs::write(&args.out, tracks.to_json())
        .with_context(|| format!("{}: cannot write", args.out.display()))?;
    eprintln!(
        "tracked {} frames in {:.2} s ({:.0} frames/s incl. decode) -> {}",
        tracks.frames.len(),
        secs,
        tracks.frames.len() as f64 / secs.max(1e-9),
        args.out.display()
    );
    let n = tracks.frames.len();
    match tracked.stopped {
        None => {}
        Some(sender::Stopped::Interrupted) => {
            anyhow::bail!("interrupted after {n} frames; the tracks so far are in {}", args.out.display())
        }
        // A camera pipe that stops mid-frame ends the call, not the tracks.
        Some(sender::Stopped::Input(e @ sender::input::InputError::Truncated { .. })) => {
            eprintln!("salam track: {e}; kept the {n} whole frames before it");
            return Ok(());
        }
        Some(sender::Stopped::Input(e)) => {
            anyhow::bail!("{e}; the {n} frames before it are in {}", args.out.display())
        }
    }
    if !args.no_score
        && args.seq.is_dir()
        && let Some(reference) = train::eval::load_reference(&args.seq)?
    {
        let s = train::eval::score(&tracks.frames, &reference);
        let regions: Vec<String> = s.regions.iter().map(|(g, v)| format!("{g:?}={v:.2}")).collect();
        println!(
            "NME mean {:.2} %  final {:.2} %  failures {:.1} %  ({} frames; {})",
            s.mean_nme,
            s.final_nme,
            100.0 * s.failure_frac,
            s.frames,
            regions.join(" ").to_lowercase()
        );
    }
    Ok(())
}
