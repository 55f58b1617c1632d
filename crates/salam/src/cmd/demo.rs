//! `salam demo`: the whole call on the bundled sample, no flags needed.
//!
//! It runs the very subcommands a user would (track → encode → decode →
//! render → lips) in-process, then writes `index.html` that shows the
//! result, so the demo can never drift from the real commands.

use anyhow::{Context, Result};
use fap::Tracks;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Arguments of `salam demo`.
#[derive(clap::Args)]
pub struct Args {
    /// Output folder.
    #[arg(long, default_value = "salam-out")]
    pub out: PathBuf,
    /// Sequence to use instead of the bundled sample.
    #[arg(long)]
    pub seq: Option<PathBuf>,
    /// Then keep a relay up on a free loopback port, replay the call into
    /// room `demo` in a loop and print the browser viewer's URL; Ctrl-C stops.
    #[arg(long)]
    pub serve: bool,
}

/// The bundled sample: `data/sample/speech_salam` under the working directory
/// (a clone's root) or, failing that, under the source tree this was built from.
fn bundled_sample() -> Result<PathBuf> {
    let rel = Path::new("data/sample/speech_salam");
    let built = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(rel);
    [rel.to_path_buf(), built].into_iter().find(|p| p.join("frames").is_dir()).context(
        "bundled sample data/sample/speech_salam not found: run from the repository root or pass --seq",
    )
}

fn path_arg(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

fn read_tracks(p: &Path) -> Result<Tracks> {
    let text = std::fs::read_to_string(p).with_context(|| format!("{}", p.display()))?;
    Tracks::from_json(&text).with_context(|| format!("{}", p.display()))
}

/// Runs `salam demo`.
pub fn run(args: Args) -> Result<()> {
    let seq = match args.seq {
        Some(s) => s,
        None => bundled_sample()?,
    };
    let out = args.out;
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let (s, o) = (path_arg(&seq), |name: &str| path_arg(&out.join(name)));
    let step = |n: usize, what: &str| eprintln!("demo [{n}/6] {what}");

    step(1, "track the FCPs");
    crate::run_command(["track", &s, "--out", &o("tracks.json")])?;
    step(2, "encode the FAP stream (with a keyframe for texture rendering)");
    crate::run_command(["encode", &s, "--out", &o("call.salam"), "--keyframe"])?;
    step(3, "decode it");
    // The sample's voice (voice.salam, spoken once by espeak-ng) rides in the stream.
    let has_voice = voice::audio_of(
        &fap::container::read(&std::fs::read(out.join("call.salam")).context("cannot read call.salam")?)
            .context("call.salam")?,
    )
    .is_some();
    if has_voice {
        crate::run_command([
            "decode",
            &o("call.salam"),
            "--out",
            &o("decoded.json"),
            "--voice",
            &o("voice.wav"),
        ])?;
    } else {
        crate::run_command(["decode", &o("call.salam"), "--out", &o("decoded.json")])?;
    }
    step(4, "render the model beside the tracked frames (cartoon and texture)");
    crate::run_command([
        "render",
        &o("call.salam"),
        "--out",
        &o("cartoon"),
        "--side-by-side",
        &s,
        "--format",
        "png,gif",
    ])?;
    crate::run_command([
        "render",
        &o("call.salam"),
        "--out",
        &o("texture"),
        "--texture",
        "--side-by-side",
        &s,
        "--format",
        "png,gif",
    ])?;
    step(5, "plot the lips");
    crate::run_command(["lips", &o("tracks.json"), "--out", &o("lips.svg")])?;
    step(6, "make the call: salam serve on loopback, salam send the stream, salam view it");
    let relayed = relay_call(&out.join("call.salam"), &out.join("call"))?;

    let tracks = read_tracks(&out.join("tracks.json"))?;
    let decoded = read_tracks(&out.join("decoded.json"))?;
    let file = std::fs::read(out.join("call.salam")).context("cannot read call.salam")?;
    let bytes = file.len();
    let payload: usize = fap::container::read(&file)
        .context("call.salam")?
        .iter()
        .map(|p| if let fap::packet::Packet::Frame(f) = p { f.payload.len() } else { 0 })
        .sum();
    let secs = tracks.frames.len() as f64 / tracks.fps;
    let [_, _, code_mean, code_max] = fap::codec::coding_error(&tracks.frames, &decoded.frames);
    let mut rows = vec![
        ("frames".to_string(), format!("{} at {} fps ({secs:.1} s)", tracks.frames.len(), tracks.fps)),
        ("FAP payload".into(), format!("{payload} B = {:.3} kbit/s", payload as f64 * 8.0 / secs / 1000.0)),
        (
            ".salam file".into(),
            format!(
                "{bytes} B incl. the one-off keyframe image = {:.2} kbit/s",
                bytes as f64 * 8.0 / secs / 1000.0
            ),
        ),
        ("coding error".into(), format!("mean {code_mean:.2} %, max {code_max:.2} % of IOD")),
    ];
    let local = std::fs::read(out.join("decoded.json")).unwrap_or_default();
    rows.push((
        "through the relay".into(),
        format!(
            "{} frames; viewer's decoded.json {} the local decode",
            read_tracks(&relayed)?.frames.len(),
            if std::fs::read(&relayed).unwrap_or_default() == local {
                "is identical to"
            } else {
                "DIFFERS from"
            }
        ),
    ));
    let relayed_voice = relayed.with_file_name("voice.wav");
    if has_voice && relayed_voice.is_file() {
        let (local, got) = (voice::read_wav(&out.join("voice.wav"))?, voice::read_wav(&relayed_voice)?);
        let same = if local == got {
            "the same samples as".to_string()
        } else {
            format!("SNR {:.1} dB against", voice::snr_db(&local, &got))
        };
        rows.push((
            "voice".into(),
            format!(
                "{:.1} s of Opus; the viewer's voice.wav has {same} the local decode (<a href=\"voice.wav\">voice.wav</a>)",
                local.len() as f64 / f64::from(voice::SAMPLE_RATE)
            ),
        ));
    }
    if let Ok(Some(reference)) = train::eval::load_reference(&seq) {
        let sc = train::eval::score(&tracks.frames, &reference);
        rows.push((
            "tracking error".into(),
            format!("mean NME {:.2} %, last frame {:.2} % (vs ground truth)", sc.mean_nme, sc.final_nme),
        ));
    }
    write_index(&out, &rows)?;
    println!("demo: wrote {}/index.html", out.display());
    for (k, v) in &rows {
        println!("  {k:<18} {v}");
    }
    if args.serve {
        // What a call sends (the live encoder: a packet per changed frame, so
        // the keyframe's pieces, riding behind them, arrive early), with the keyframe.
        crate::run_command(["encode", &s, "--live", "--keyframe", "--out", &o("live.salam")])?;
        return serve_forever(&out.join("live.salam"));
    }
    Ok(())
}

/// Kills a child process (the relay, a sender) on every exit path.
struct Relay(std::process::Child);

impl Drop for Relay {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `salam` itself as a child process, in its own process group on Unix:
/// a terminal's Ctrl-C then reaches only the demo, which stops its
/// children in order.
fn salam_child(args: &[&str]) -> Result<std::process::Command> {
    let exe = std::env::current_exe().context("cannot find the salam executable")?;
    let mut cmd = std::process::Command::new(exe);
    cmd.args(args).env_remove("SALAM_SECRET");
    #[cfg(unix)]
    std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
    Ok(cmd)
}

/// Starts `salam serve` on an ephemeral loopback port; returns it and its `HOST:PORT`.
fn start_relay() -> Result<(Relay, String)> {
    use std::io::BufRead as _;
    let mut child = salam_child(&["serve", "--addr", "127.0.0.1:0"])?
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .context("cannot start salam serve")?;
    let stdout = child.stdout.take().context("salam serve: no stdout")?;
    let relay = Relay(child);
    let mut line = String::new();
    std::io::BufReader::new(stdout).read_line(&mut line).context("salam serve: no address")?;
    let addr =
        line.trim().strip_prefix("listening on http://").context("salam serve: unexpected first line")?;
    Ok((relay, addr.to_string()))
}

/// `demo --serve`: a relay with the browser viewer and `clip` replayed
/// into room `demo` at its frame rate in a loop (`salam send --loop`: one
/// stream, restarting at its header), until Ctrl-C or SIGTERM; then the
/// sender and the relay are stopped and it returns.
fn serve_forever(clip: &Path) -> Result<()> {
    use std::io::Write as _;
    use std::sync::atomic::{AtomicBool, Ordering};
    let stop = std::sync::Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    // The handlers are installed before the URL is printed: whoever reads it may signal at once.
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        rt.block_on(async {
            let signal = super::serve::shutdown_signal();
            futures_util::pin_mut!(signal);
            // The first poll installs the handlers.
            if futures_util::poll!(&mut signal).is_pending() {
                let _ = ready_tx.send(());
                signal.await;
            }
        });
        flag.store(true, Ordering::SeqCst);
    });
    let _ = ready_rx.recv();
    let (mut relay, addr) = start_relay()?;
    let server = format!("ws://{addr}");
    let clip = path_arg(clip);
    println!("demo: viewer at http://{addr}/room/demo (the call replays in a loop; Ctrl-C stops)");
    std::io::stdout().flush()?;
    let mut sender = Relay(
        salam_child(&["send", &clip, "--server", &server, "--room", "demo", "--realtime", "--loop"])?
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .context("cannot start salam send")?,
    );
    while !stop.load(Ordering::SeqCst) {
        if let Some(status) = relay.0.try_wait()? {
            anyhow::bail!("the relay exited ({status})");
        }
        if let Some(status) = sender.0.try_wait()? {
            anyhow::bail!("salam send --loop exited ({status})");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // Sender first (so the relay sees it leave), then the relay.
    drop(sender);
    drop(relay);
    eprintln!("demo: stopped the sender and the relay");
    Ok(())
}

/// Runs a real relay (`salam serve` as a child process on an ephemeral
/// loopback port), a viewer and a sender through it; returns the viewer's
/// `decoded.json`.
fn relay_call(clip: &Path, view_dir: &Path) -> Result<PathBuf> {
    let (relay, addr) = start_relay()?;
    let addr = addr.as_str();
    let server = format!("ws://{addr}");
    let _ = std::fs::remove_dir_all(view_dir);
    let viewer = {
        let (server, dir) = (server.clone(), path_arg(view_dir));
        std::thread::spawn(move || {
            crate::run_command([
                "view",
                "--server",
                &server,
                "--room",
                "demo",
                "--out",
                &dir,
                "--duration",
                "60",
            ])
        })
    };
    // Send only once the viewer is in the room, so it sees the stream from its first packet.
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let t0 = std::time::Instant::now();
    while !rt.block_on(client::loadgen::http_get(addr, "/rooms")).unwrap_or_default().contains("\"demo\"") {
        anyhow::ensure!(t0.elapsed().as_secs() < 10, "the viewer did not join the relay within 10 s");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    crate::run_command(["send", &path_arg(clip), "--server", &server, "--room", "demo"])?;
    viewer.join().map_err(|_| anyhow::anyhow!("the viewer thread panicked"))??;
    drop(relay);
    std::fs::read_dir(view_dir)
        .with_context(|| format!("{}", view_dir.display()))?
        .flatten()
        .map(|e| e.path().join("decoded.json"))
        .find(|p| p.is_file())
        .with_context(|| format!("the viewer wrote no decoded.json under {}", view_dir.display()))
}

fn write_index(out: &Path, rows: &[(String, String)]) -> Result<()> {
    let audio = if out.join("voice.wav").is_file() {
        r#"<p>The voice: <audio controls src="voice.wav"></audio></p>"#
    } else {
        ""
    };
    let mut table = String::new();
    for (k, v) in rows {
        let _ = writeln!(table, "<tr><th>{k}</th><td>{v}</td></tr>");
    }
    let html = format!(
        r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>Salam demo</title>
<style>body{{font-family:sans-serif;margin:2em;max-width:1400px}}img{{max-width:100%}}th{{text-align:left;padding-right:1em}}</style>
</head><body>
<h1>Salam demo</h1>
<p>Left: the sender's frames with the tracked FCPs. Right: what the receiver animates from the decoded stream.</p>
<table>{table}</table>
{audio}<h2>Cartoon model</h2><img src="cartoon/render.gif" alt="cartoon model beside the tracked frames">
<h2>Texture mode (keyframe warped by the mesh)</h2><img src="texture/render.gif" alt="texture-mapped model beside the tracked frames">
<h2>Lips (mouth width and opening)</h2><img src="lips.svg" alt="lip plot">
<p>The call went through a real relay on loopback (<code>salam serve</code>, <code>salam send</code>, <code>salam view</code>); the viewer's output is in <a href="call/">call/</a>.</p>
<p>Files: <a href="tracks.json">tracks.json</a>, <a href="call.salam">call.salam</a>, <a href="decoded.json">decoded.json</a>.</p>
</body></html>
"#
    );
    std::fs::write(out.join("index.html"), html)
        .with_context(|| format!("cannot write {}/index.html", out.display()))
}
