//! `salam eval DATA_DIR --report OUT_DIR`: the numbers a codec user would
//! trust, per sequence and overall, from one command (see [`crate::eval`]):
//! tracking accuracy (default, live, paper), the file and live encoders'
//! rates and error, rate–distortion curves, texture-mode fidelity and the
//! H.264 baseline. Writes `report.json`, `report.html` and `strips/`; a
//! sequence that fails is reported and the rest measured, and the exit
//! status is non-zero when any failed.

use crate::eval::report::{H264Settings, Settings};
use crate::eval::{fidelity, h264, html, run};
use anyhow::{Context, Result, bail};
use std::path::PathBuf;

/// Arguments of `salam eval`.
#[derive(clap::Args)]
pub struct Args {
    /// A folder of sequences (searched two levels deep for folders with `frames/`),
    /// e.g. ../shared/data, or one sequence.
    pub data: PathBuf,
    /// Output folder for report.json, report.html and strips/.
    #[arg(long)]
    pub report: PathBuf,
    /// At most this many frames per sequence (quick runs).
    #[arg(long)]
    pub frames: Option<usize>,
    /// qscale values of the rate–distortion curve.
    #[arg(long, value_delimiter = ',', default_value = "16,32,64,128")]
    pub qscale: Vec<u16>,
    /// --max-delay values (ms) of the live wire-rate curve.
    #[arg(long, value_delimiter = ',', default_value = "0,100,200,500")]
    pub max_delay: Vec<f64>,
    /// x264 CRF values of the H.264 baseline.
    #[arg(long, value_delimiter = ',', default_value = "26,32,38,44,51")]
    pub crf: Vec<u32>,
    /// Frame-size factors of the H.264 baseline (1 = full size).
    #[arg(long, value_delimiter = ',', default_value = "1,0.5,0.25")]
    pub scale: Vec<f64>,
    /// x264 preset.
    #[arg(long, default_value = "medium")]
    pub preset: String,
    /// Skip the H.264 baseline even when ffmpeg is on PATH.
    #[arg(long)]
    pub no_h264: bool,
}

/// Runs `salam eval`.
pub fn run(a: Args) -> Result<()> {
    if run::find_sequences(&a.data).is_empty() {
        bail!("{}: no sequences (folders with frames/)", a.data.display());
    }
    if a.scale.iter().any(|s| !(s.is_finite() && *s > 0.0 && *s <= 1.0)) {
        bail!("--scale: each factor must be in (0, 1]");
    }
    std::fs::create_dir_all(&a.report).with_context(|| format!("cannot create {}", a.report.display()))?;
    let note = if a.no_h264 { Some("--no-h264 given".to_string()) } else { h264::unavailable() };
    let settings = Settings {
        frames_limit: a.frames,
        qscales: a.qscale,
        default_qscale: fap::codec::Params::default().qscale,
        max_delays_ms: a.max_delay,
        face_dilate_iod: fidelity::DILATE_IOD,
        h264: H264Settings {
            available: note.is_none(),
            note,
            crfs: a.crf,
            scales: a.scale,
            preset: a.preset,
        },
    };
    let report = run::run(&a.data, settings, &a.report);
    let json = serde_json::to_string_pretty(&report)?;
    std::fs::write(a.report.join("report.json"), json + "\n").context("cannot write report.json")?;
    std::fs::write(a.report.join("report.html"), html::page(&report, &a.report))
        .context("cannot write report.html")?;
    print_table(&report);
    if let Some(n) = &report.settings.h264.note {
        println!("H.264 baseline not run: {n}");
    }
    println!(
        "{} sequences in {:.1} s; wrote {}/report.json and report.html",
        report.sequences.len(),
        report.elapsed_s,
        a.report.display()
    );
    if !report.failed.is_empty() {
        bail!(
            "{} of {} sequences failed: {}",
            report.failed.len(),
            report.sequences.len(),
            report.failed.join(", ")
        );
    }
    Ok(())
}

/// The headline table on the terminal (markdown, pasteable).
fn print_table(r: &crate::eval::report::Report) {
    let mut head = vec!["sequence"];
    head.extend(html::HEADLINE);
    println!("| {} |", head.join(" | "));
    println!("|{}", "---|".repeat(head.len()));
    for e in &r.sequences {
        let cells = match (&e.result, &e.error) {
            (Some(res), _) => html::headline(res),
            (None, err) => vec![format!("FAILED: {}", err.as_deref().unwrap_or(""))],
        };
        println!("| {} | {} |", e.name, cells.join(" | "));
    }
}
