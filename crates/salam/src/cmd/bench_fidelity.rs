//! `salam bench fidelity`: how close texture mode comes to the real frames,
//! and what H.264 needs to do as well — on the ground-truth FCPs, so the
//! figures are the renderer's and the coder's, not the tracker's (`salam
//! eval` measures the tracked pipeline with the same code, [`crate::eval`]).
//!
//! For every sequence of DATA_DIR (frames/ + fcp_gt.json): the face model is
//! built from frame 1, posed from (a) the ground-truth FCPs and (b) the FCPs
//! decoded from the live (hold-band) stream of those FCPs, rendered in
//! texture mode (texture = frame 1; for (b) the JPEG keyframe the stream
//! carries) and compared with the real frames 2..N over the face region:
//! PSNR and SSIM. Then the same frames go through ffmpeg/libx264 at several
//! CRFs (and `--scale` frame sizes); the H.264 rate that matches our SSIM
//! is divided by our stream's.

use crate::eval::coding::{self, Clip};
use crate::eval::fidelity::{self, Frames, Score};
use crate::eval::h264;
use crate::eval::html::ratio_cell;
use anyhow::{Context, Result, bail};
use fap::Tracks;
use image::DynamicImage;
use receiver::{Mode, Player, Texture};
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `salam bench fidelity`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of sequences (each with frames/ and fcp_gt.json).
    #[arg(default_value = "../shared/data/synth")]
    pub data_dir: PathBuf,
    /// x264 CRF values to try.
    #[arg(long, value_delimiter = ',', default_value = "23,30,36,42,47,51")]
    pub crf: Vec<u32>,
    /// Frame-size factors to try H.264 at (scaled down, encoded, scaled back up).
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub scale: Vec<f64>,
    /// x264 preset.
    #[arg(long, default_value = "medium")]
    pub preset: String,
    /// Skip the H.264 comparison (no ffmpeg needed).
    #[arg(long)]
    pub no_h264: bool,
    /// Use at most this many frames per sequence.
    #[arg(long)]
    pub frames: Option<usize>,
    /// Only sequences whose name contains this.
    #[arg(long)]
    pub only: Option<String>,
    /// Face-region dilation, as a fraction of the inter-ocular distance.
    #[arg(long, default_value_t = fidelity::DILATE_IOD)]
    pub dilate: f32,
    /// Write the results as JSON here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

fn load_gt(dir: &Path, limit: Option<usize>) -> Result<(Tracks, f64)> {
    let gt_path = dir.join("fcp_gt.json");
    let text =
        std::fs::read_to_string(&gt_path).with_context(|| format!("cannot read {}", gt_path.display()))?;
    let mut gt = Tracks::from_json(&text).with_context(|| format!("{}", gt_path.display()))?;
    if let Some(n) = limit {
        gt.frames.truncate(n.max(2));
    }
    let fps = std::fs::read_to_string(dir.join("meta.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("fps").and_then(|f| f.as_f64()))
        .filter(|f| *f > 0.0)
        .unwrap_or(25.0);
    Ok((gt, fps))
}

/// Runs `salam bench fidelity`.
pub fn run(a: Args) -> Result<()> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(&a.data_dir)
        .with_context(|| format!("cannot read {}", a.data_dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("fcp_gt.json").is_file() && p.join("frames").is_dir())
        .filter(|p| a.only.as_ref().is_none_or(|o| p.to_string_lossy().contains(o.as_str())))
        .collect();
    dirs.sort();
    if dirs.is_empty() {
        bail!("{}: no sequence folders with frames/ and fcp_gt.json", a.data_dir.display());
    }
    if !a.no_h264
        && let Some(why) = h264::unavailable()
    {
        bail!("{why} (or pass --no-h264)");
    }
    let tmp = std::env::temp_dir().join(format!("salam-fidelity-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let crfs = if a.no_h264 { vec![] } else { a.crf.clone() };
    let bar = indicatif::ProgressBar::new((dirs.len() * (2 + crfs.len() * a.scale.len())) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("fidelity {bar:40} {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut rows = Vec::new();
    let mut table = String::from(
        "| sequence | frames | GT PSNR dB | GT SSIM | GT on JPEG key SSIM | stream PSNR dB | stream SSIM | payload kbit/s | envelope kbit/s | H.264 kbit/s at equal SSIM | ratio vs payload | ratio vs envelope | whole clip incl. keyframes |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for dir in &dirs {
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        bar.set_message(name.clone());
        let (gt, fps) = load_gt(dir, a.frames)?;
        let frames = Frames::load(dir, &gt.frames, a.dilate)?;
        let (w, h) = frames.size();
        let n = gt.frames.len();
        let dur = n as f64 / fps;
        let kbps = |b: u64| b as f64 * 8.0 / dur / 1000.0;
        let first = DynamicImage::ImageLuma8(frames.images[0].clone());
        let on_frame1 =
            Player::from_neutral(&gt.frames[0], w, h, Mode::Independent, Some(Texture::from_image(&first)))?;
        let gt_score = fidelity::score_texture(&frames, &on_frame1, &gt.frames);
        bar.inc(1);
        // The live hold-band encoder: these ratios were first measured with it
        // (conservative beside the look-ahead encoders).
        let blob = fidelity::keyframe_blob(dir, &gt.frames[0])?;
        let clip = Clip { frames: &gt.frames, confidence: None, fps, size: (w as u16, h as u16) };
        let params = fap::codec::Params::default();
        let stream = coding::code(&clip, &params, fap::clip::Planner::Hold, Some(blob.clone()))
            .with_context(|| name.clone())?;
        let on_key = fidelity::player(&gt.frames[0], (w, h), Some(&blob))?;
        let st_score = fidelity::score_texture(&frames, &on_key, &stream.decoded);
        // Ground-truth FCPs on the stream's JPEG keyframe: splits the stream's
        // loss into keyframe compression and FAP coding.
        let gtj_score = fidelity::score_texture(&frames, &on_key, &gt.frames);
        bar.inc(1);
        let (payload, packet) = (stream.stats.payload_bytes, stream.stats.packet_bytes);
        let all = coding::stream_bytes(&stream.packets);
        let mut runs = Vec::new();
        for &s in &a.scale {
            for &crf in &crfs {
                runs.push(h264::encode(&frames, fps, s, crf, &a.preset, &tmp).with_context(|| name.clone())?);
                bar.inc(1);
            }
        }
        let score = |s: &Score| json!({"psnr": s.psnr, "ssim": s.ssim});
        let mut row = json!({
            "sequence": name, "frames": n, "fps": fps,
            "gt": score(&gt_score), "gt_jpeg_keyframe": score(&gtj_score),
            "stream": {"psnr": st_score.psnr, "ssim": st_score.ssim, "packet_bytes": packet,
                       "payload_bytes": payload, "header_bytes": all - packet,
                       "payload_kbps": kbps(payload), "envelope_kbps": kbps(packet)},
        });
        let vs_payload = h264::cheapest_match(&runs, st_score.ssim, kbps(payload), true);
        let vs_envelope = h264::cheapest_match(&runs, st_score.ssim, kbps(packet), true);
        let vs_all = h264::cheapest_match(&runs, st_score.ssim, kbps(all), false);
        let h_kbps = vs_payload.as_ref().map_or("-".into(), |m| format!("{:.1}", m.h264_kbps));
        if !runs.is_empty() {
            row["h264"] = json!(runs);
            row["match"] = json!({"vs_payload": vs_payload, "vs_envelope": vs_envelope, "vs_stream": vs_all});
        }
        table.push_str(&format!(
            "| {name} | {n} | {:.2} | {:.4} | {:.4} | {:.2} | {:.4} | {:.3} | {:.3} | {h_kbps} | {} | {} | {} |\n",
            gt_score.psnr,
            gt_score.ssim,
            gtj_score.ssim,
            st_score.psnr,
            st_score.ssim,
            kbps(payload),
            kbps(packet),
            ratio_cell(vs_payload.as_ref()),
            ratio_cell(vs_envelope.as_ref()),
            ratio_cell(vs_all.as_ref()),
        ));
        rows.push(row);
    }
    bar.finish_and_clear();
    let _ = std::fs::remove_dir_all(&tmp);
    println!("{table}");
    if !crfs.is_empty() {
        println!("H.264 per size and CRF (kbit/s incl. IDR / SSIM):");
        for r in &rows {
            let runs = r["h264"].as_array().cloned().unwrap_or_default();
            let cells: Vec<String> = runs
                .iter()
                .map(|x| {
                    format!(
                        "{}x{} crf{} {:.1}/{:.4}",
                        x["width"],
                        x["height"],
                        x["crf"],
                        x["kbps"].as_f64().unwrap_or(0.0),
                        x["ssim"].as_f64().unwrap_or(0.0)
                    )
                })
                .collect();
            println!("  {}: {}", r["sequence"].as_str().unwrap_or(""), cells.join(", "));
        }
    }
    if let Some(p) = &a.out {
        std::fs::write(p, serde_json::to_string_pretty(&json!({"sequences": rows}))?)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    Ok(())
}
