//! `salam eval DATA_DIR --report OUT_DIR`: the numbers that matter, per clip,
//! from one command — tracking error (paper mode, live and file default),
//! drift, failures, tracking speed, bitrate and the error coding adds, both
//! for a file (tracked whole, look-ahead encoder) and for a live call
//! (frame by frame, as `salam send` does).
//!
//! It uses the same library calls as `track`, `encode` and `decode`, so what
//! it reports is what users get. Writes `report.json` and `report.html`.

use anyhow::{Context, Result, bail};
use fap::clip::Planner;
use fap::codec::Params;
use fap::{FcpSet, Tracks};
use sender::{Method, TrackOptions};
use serde_json::json;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `salam eval`.
#[derive(clap::Args)]
pub struct Args {
    /// A folder of sequences (searched two levels deep for `frames/` + `fcp_init.json`),
    /// e.g. ../shared/data, or one sequence.
    pub data: PathBuf,
    /// Output folder for report.json and report.html.
    #[arg(long)]
    pub report: PathBuf,
    /// Skip the paper-mode baseline (faster).
    #[arg(long)]
    pub no_paper: bool,
}

fn is_seq(p: &Path) -> bool {
    p.join("frames").is_dir() && p.join("fcp_init.json").is_file()
}

/// Sequences under `root`, sorted, at most two levels down (`data/synth/NAME`).
fn find_sequences(root: &Path) -> Vec<PathBuf> {
    if is_seq(root) {
        return vec![root.to_path_buf()];
    }
    let mut out = Vec::new();
    let mut dirs = vec![(root.to_path_buf(), 0)];
    while let Some((d, depth)) = dirs.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            if is_seq(&p) {
                out.push(p);
            } else if p.is_dir() && depth < 1 {
                dirs.push((p, depth + 1));
            }
        }
    }
    out.sort();
    out
}

fn track(seq: &Path, method: Method, live: bool) -> Result<(Tracks, f64)> {
    let t0 = Instant::now();
    let opts = TrackOptions { method, live, ..TrackOptions::default() };
    let tracks =
        sender::track_sequence(seq, &opts, &mut |_, _| {}).with_context(|| format!("{}", seq.display()))?;
    let fps = tracks.frames.len() as f64 / t0.elapsed().as_secs_f64().max(1e-9);
    Ok((tracks, fps))
}

fn eval_one(seq: &Path, paper: bool) -> Result<serde_json::Value> {
    let name = seq.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let reference = sender::eval::load_reference(seq).with_context(|| format!("{}", seq.display()))?;
    let score = |t: &Tracks| {
        reference.as_ref().map(|r| {
            let s = sender::eval::score(&t.frames, r);
            let regions: serde_json::Map<_, _> =
                s.regions.iter().map(|(r, v)| (format!("{r:?}").to_lowercase(), json!(v))).collect();
            json!({"mean_nme": s.mean_nme, "final_nme": s.final_nme, "failure_frac": s.failure_frac, "regions": regions})
        })
    };
    // What a file gets (tracked whole, look-ahead encoder) and what a live
    // call sends (frame by frame, both stages).
    let (tracks, _) = track(seq, Method::Default, false)?;
    let (live_tracks, track_fps) = track(seq, Method::Default, true)?;
    let paper_score = if paper { score(&track(seq, Method::Paper, true)?.0) } else { None };

    let (w, h) = sender::input::FrameSource::open(seq)
        .map(|s| (s.width().min(65535) as u16, s.height().min(65535) as u16))
        .with_context(|| format!("{}", seq.display()))?;
    let secs = tracks.frames.len() as f64 / tracks.fps;
    let code = |t: &Tracks, live: bool| -> Result<serde_json::Value> {
        let t0 = Instant::now();
        let (packets, stats) = fap::clip::encode_clip(
            &Params::default(),
            &t.frames,
            None,
            t.fps,
            (w, h),
            None,
            if live { Planner::live(t.fps) } else { Planner::File },
        );
        let file = fap::container::write(&packets);
        let (_, decoded) = fap::codec::decode_packets(&packets).context("decoding our own stream")?;
        let codec_fps = t.frames.len() as f64 / t0.elapsed().as_secs_f64().max(1e-9);
        let decoded: Vec<FcpSet> = decoded.iter().map(|f| f.fcps).collect();
        if decoded.len() != t.frames.len() {
            bail!("{}: decoded {} of {} frames", seq.display(), decoded.len(), t.frames.len());
        }
        let [mean, max, all_mean, all_max] = fap::codec::coding_error(&t.frames, &decoded);
        Ok(json!({
            "payload_kbps": stats.payload_bytes as f64 * 8.0 / secs / 1000.0,
            "packet_kbps": stats.packet_bytes as f64 * 8.0 / secs / 1000.0,
            "file_kbps": file.len() as f64 * 8.0 / secs / 1000.0,
            "error_mean_pct_iod": mean,
            "error_max_pct_iod": max,
            "error_all_mean_pct_iod": all_mean,
            "error_all_max_pct_iod": all_max,
            "encode_decode_frames_per_s": codec_fps,
        }))
    };
    Ok(json!({
        "name": name,
        "path": seq.display().to_string(),
        "frames": tracks.frames.len(),
        "fps": tracks.fps,
        "tracking": {
            "default": score(&tracks),
            "live": score(&live_tracks),
            "paper": paper_score,
            "frames_per_s_incl_decode": track_fps,
        },
        "coding": code(&tracks, false)?,
        "coding_live": code(&live_tracks, true)?,
    }))
}

/// Runs `salam eval`.
pub fn run(args: Args) -> Result<()> {
    let seqs = find_sequences(&args.data);
    if seqs.is_empty() {
        bail!("{}: no sequences (folders with frames/ and fcp_init.json)", args.data.display());
    }
    std::fs::create_dir_all(&args.report)
        .with_context(|| format!("cannot create {}", args.report.display()))?;
    let bar = indicatif::ProgressBar::new(seqs.len() as u64);
    let mut rows = Vec::new();
    for s in &seqs {
        bar.set_message(s.display().to_string());
        rows.push(eval_one(s, !args.no_paper)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    let report = json!({"sequences": rows, "codec_params": format!("{:?}", Params::default())});
    let text = serde_json::to_string_pretty(&report)?;
    std::fs::write(args.report.join("report.json"), text).context("cannot write report.json")?;
    let table = render_table(&rows);
    print!("{table}");
    let html = format!(
        "<!doctype html><html><head><meta charset=\"utf-8\"><title>Salam eval</title></head><body>\
         <h1>Salam evaluation</h1><p>NME: mean tracked-point error / inter-ocular distance (points 9–27), %, \
         over the 13 tracked points and frames 2..N.</p><pre>{}</pre></body></html>\n",
        table.replace('&', "&amp;").replace('<', "&lt;")
    );
    std::fs::write(args.report.join("report.html"), html).context("cannot write report.html")?;
    println!("wrote {}/report.json and report.html", args.report.display());
    Ok(())
}

fn render_table(rows: &[serde_json::Value]) -> String {
    let f = |v: &serde_json::Value| v.as_f64().map_or("-".to_string(), |x| format!("{x:.2}"));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<34} {:>6} | {:>7} {:>7} {:>6} | {:>7} | {:>7} {:>6} | {:>8} | {:>7} {:>7} {:>7} | {:>7} {:>7}",
        "sequence",
        "frames",
        "NME %",
        "final",
        "fail%",
        "live",
        "paper",
        "fail%",
        "track/s",
        "kbit/s",
        "err %",
        "max %",
        "live kb",
        "err %"
    );
    for r in rows {
        let d = &r["tracking"]["default"];
        let p = &r["tracking"]["paper"];
        let c = &r["coding"];
        let pct = |v: &serde_json::Value| v.as_f64().map_or("-".to_string(), |x| format!("{:.1}", x * 100.0));
        let _ = writeln!(
            s,
            "{:<34} {:>6} | {:>7} {:>7} {:>6} | {:>7} | {:>7} {:>6} | {:>8.0} | {:>7.3} {:>7} {:>7} | {:>7.3} {:>7}",
            r["name"].as_str().unwrap_or(""),
            r["frames"],
            f(&d["mean_nme"]),
            f(&d["final_nme"]),
            pct(&d["failure_frac"]),
            f(&r["tracking"]["live"]["mean_nme"]),
            f(&p["mean_nme"]),
            pct(&p["failure_frac"]),
            r["tracking"]["frames_per_s_incl_decode"].as_f64().unwrap_or(0.0),
            c["payload_kbps"].as_f64().unwrap_or(0.0),
            f(&c["error_mean_pct_iod"]),
            f(&c["error_max_pct_iod"]),
            r["coding_live"]["payload_kbps"].as_f64().unwrap_or(0.0),
            f(&r["coding_live"]["error_mean_pct_iod"]),
        );
    }
    s
}
