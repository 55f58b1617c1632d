//! `salam bench wire`: what a call costs on the link, per clip — payload,
//! envelope, whole `.salam` file and wire kbit/s (websocket + TCP/IPv4 +
//! Ethernet headers, [`WIRE_OVERHEAD_BYTES`] per message),
//! for the file encoder and the live one at each look-ahead, and the wire
//! rate of the live encoder (default look-ahead) at each `--max-delay`. Input: each clip's
//! reference points (synth: `fcp_gt.json`, real: `landmarks_ref.json`), so
//! the numbers are the coder's, not the tracker's.

use crate::eval::coding::{Clip, WIRE_OVERHEAD_BYTES, code};
use crate::eval::report::Rates;
use anyhow::{Context, bail};
use fap::clip::Planner;
use fap::codec::Params;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};

/// Arguments of `salam bench wire`.
#[derive(clap::Args)]
pub struct Args {
    /// Clip folders, or folders of clip folders (each with fcp_gt.json or landmarks_ref.json).
    #[arg(required = true)]
    clips: Vec<PathBuf>,
    /// Look-ahead values (frames) of the live encoder to measure.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2,3,5,10")]
    latency_frames: Vec<usize>,
    /// Batching delays (ms) to measure the live wire rate at.
    #[arg(long, value_delimiter = ',', default_value = "0,100,200")]
    max_delay: Vec<f64>,
    /// Print one JSON object instead of the tables.
    #[arg(long)]
    json: bool,
}

fn clip_dirs(roots: &[PathBuf]) -> Vec<PathBuf> {
    let is_clip = |p: &Path| p.join("fcp_gt.json").is_file() || p.join("landmarks_ref.json").is_file();
    let mut out = vec![];
    for r in roots {
        if is_clip(r) {
            out.push(r.clone());
            continue;
        }
        let mut sub: Vec<PathBuf> = std::fs::read_dir(r)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect();
        sub.sort();
        out.extend(clip_dirs(&sub).into_iter().filter(|p| is_clip(p)));
    }
    out
}

/// One encoder run on one clip: rates (kbit/s) and coding error (% IOD),
/// measured as `salam eval` measures them.
fn run_one(input: &super::encode::Input, planner: Planner, params: &Params) -> anyhow::Result<Rates> {
    let clip = Clip {
        frames: &input.frames,
        confidence: input.confidence.as_deref(),
        fps: input.fps,
        size: (input.width, input.height),
    };
    Ok(code(&clip, params, planner, None)?.rates)
}

fn row(r: &Rates) -> Value {
    json!({"payload_kbps": r.payload_kbps, "envelope_kbps": r.envelope_kbps, "file_kbps": r.file_kbps, "wire_kbps": r.wire_kbps,
        "error_mean_pct_iod": r.error_mean_pct_iod, "error_max_pct_iod": r.error_max_pct_iod})
}

/// Runs `salam bench wire`.
pub fn run(a: Args) -> anyhow::Result<()> {
    let dirs = clip_dirs(&a.clips);
    if dirs.is_empty() {
        bail!("no clip folders (with fcp_gt.json or landmarks_ref.json) under {:?}", a.clips);
    }
    let mut clips = vec![];
    let bar = super::progress_bar(dirs.len(), "bench wire", "clips");
    for d in &dirs {
        let file = ["fcp_gt.json", "landmarks_ref.json"].map(|f| d.join(f)).into_iter().find(|p| p.is_file());
        let Some(file) = file else { continue };
        let input = super::encode::load_json(&file, None)?;
        let name =
            d.file_name().map_or_else(|| d.display().to_string(), |n| n.to_string_lossy().into_owned());
        bar.set_message(name.clone());
        let p = Params::default();
        // A file is not latency-bound: as many frames per packet as the envelope allows.
        let whole = crate::eval::coding::file_params(&p);
        let file_enc = run_one(&input, Planner::File, &whole).with_context(|| name.clone())?;
        let hold = run_one(&input, Planner::Hold, &p).with_context(|| name.clone())?;
        let mut lags = vec![];
        for &n in &a.latency_frames {
            lags.push((n, run_one(&input, Planner::Lag(n), &p).with_context(|| name.clone())?));
        }
        let mut delays = vec![];
        for &ms in &a.max_delay {
            let fpp = super::send::frames_per_packet(ms, input.fps);
            let q = Params { frames_per_packet: fpp, ..Params::default() };
            delays.push((ms, run_one(&input, Planner::live(input.fps), &q).with_context(|| name.clone())?));
        }
        clips.push((name, input.fps, input.frames.len(), file_enc, hold, lags, delays));
        bar.inc(1);
    }
    bar.finish_and_clear();
    if a.json {
        let v: Vec<Value> = clips
            .iter()
            .map(|(name, fps, n, f, h, lags, delays)| {
                json!({"clip": name, "fps": fps, "frames": n, "file": row(f), "live_hold": row(h),
                "live": lags.iter().map(|(k, r)| json!({"latency_frames": k, "run": row(r)})).collect::<Vec<_>>(),
                "max_delay": delays.iter().map(|(ms, r)| json!({"max_delay_ms": ms, "run": row(r)})).collect::<Vec<_>>()})
            })
            .collect();
        println!("{}", json!({"wire_overhead_bytes": WIRE_OVERHEAD_BYTES, "clips": v}));
        return Ok(());
    }
    println!(
        "File encoder (16 frames per packet) and live hold-band encoder (1 frame per message); kbit/s, error % IOD mean/max on the tracked points:"
    );
    println!(
        "| clip | file: payload / envelope / whole file / wire | err | live hold: payload / wire | err |"
    );
    println!("|---|---|---|---|---|");
    for (name, _, _, f, h, _, _) in &clips {
        println!(
            "| {name} | {:.3} / {:.3} / {:.3} / {:.2} | {:.2} / {:.2} | {:.3} / {:.2} | {:.2} / {:.2} |",
            f.payload_kbps,
            f.envelope_kbps,
            f.file_kbps,
            f.wire_kbps,
            f.error_mean_pct_iod,
            f.error_max_pct_iod,
            h.payload_kbps,
            h.wire_kbps,
            h.error_mean_pct_iod,
            h.error_max_pct_iod
        );
    }
    println!("\nLive look-ahead (--latency-frames N): payload kbit/s, error mean/max % IOD");
    let head: Vec<String> = a.latency_frames.iter().map(|n| format!("N={n}")).collect();
    println!("| clip | {} |", head.join(" | "));
    println!("|---|{}", "---|".repeat(head.len()));
    for (name, _, _, _, _, lags, _) in &clips {
        let cells: Vec<String> = lags
            .iter()
            .map(|(_, r)| {
                format!("{:.3} ({:.2}/{:.2})", r.payload_kbps, r.error_mean_pct_iod, r.error_max_pct_iod)
            })
            .collect();
        println!("| {name} | {} |", cells.join(" | "));
    }
    println!(
        "\nLive wire rate by --max-delay (default look-ahead; +{} B per message): wire kbit/s (envelope kbit/s)",
        WIRE_OVERHEAD_BYTES
    );
    let head: Vec<String> = a.max_delay.iter().map(|ms| format!("{ms} ms")).collect();
    println!("| clip | {} |", head.join(" | "));
    println!("|---|{}", "---|".repeat(head.len()));
    for (name, _, _, _, _, _, delays) in &clips {
        let cells: Vec<String> =
            delays.iter().map(|(_, r)| format!("{:.2} ({:.3})", r.wire_kbps, r.envelope_kbps)).collect();
        println!("| {name} | {} |", cells.join(" | "));
    }
    Ok(())
}
