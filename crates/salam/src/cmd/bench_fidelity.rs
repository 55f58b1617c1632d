//! `salam bench fidelity`: how close texture mode comes to the real frames,
//! and what H.264 needs to do as well.
//!
//! For every sequence of DATA_DIR (frames/ + fcp_gt.json): the face model is
//! built from frame 1, posed from (a) the ground-truth FCPs and (b) the FCPs
//! decoded from the default `.salam` stream of those FCPs, rendered in
//! texture mode (texture = frame 1; for (b) the JPEG keyframe the stream
//! carries) and compared with the real frames 2..N over the face region
//! (convex hull of that frame's ground-truth FCPs, dilated by 0.1 IOD):
//! PSNR and SSIM. Then the same frames go through ffmpeg/libx264 at several
//! CRFs; the H.264 bitrate that matches our SSIM (log-linear between the
//! bracketing CRFs) is divided by our stream's bitrate.

use anyhow::{Context, Result, bail};
use fap::{FcpSet, Tracks};
use image::{DynamicImage, GrayImage};
use receiver::metrics::{Gray, Mask, psnr, ssim};
use receiver::{FaceModel, Mode, RenderOptions, Texture, render};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Arguments of `salam bench fidelity`.
#[derive(clap::Args)]
pub struct Args {
    /// Folder of sequences (each with frames/ and fcp_gt.json).
    #[arg(default_value = "../shared/data/synth")]
    pub data_dir: PathBuf,
    /// x264 CRF values to try.
    #[arg(long, value_delimiter = ',', default_value = "23,30,36,42,47,51")]
    pub crf: Vec<u32>,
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
    #[arg(long, default_value = "0.1")]
    pub dilate: f32,
    /// Write the results as JSON here.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Mean PSNR/SSIM of a list of frames over frames 2..N.
#[derive(Debug, Clone, Copy, Default)]
struct Score {
    psnr: f64,
    ssim: f64,
}

struct Seq {
    name: String,
    fps: f64,
    gt: Vec<FcpSet>,
    frames: Vec<GrayImage>,
    masks: Vec<Mask>,
}

fn load_seq(dir: &Path, limit: Option<usize>, dilate: f32) -> Result<Seq> {
    let gt_path = dir.join("fcp_gt.json");
    let text =
        std::fs::read_to_string(&gt_path).with_context(|| format!("cannot read {}", gt_path.display()))?;
    let mut gt = Tracks::from_json(&text).with_context(|| format!("{}", gt_path.display()))?.frames;
    if let Some(n) = limit {
        gt.truncate(n.max(2));
    }
    let fps = std::fs::read_to_string(dir.join("meta.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v.get("fps").and_then(|f| f.as_f64()))
        .filter(|f| *f > 0.0)
        .unwrap_or(25.0);
    let mut frames = Vec::with_capacity(gt.len());
    for k in 0..gt.len() {
        let p = super::render::seq_frame(dir, k)?;
        frames.push(image::open(&p).with_context(|| format!("cannot read {}", p.display()))?.to_luma8());
    }
    let (w, h) = frames[0].dimensions();
    let masks =
        gt.iter().map(|f| Mask::hull(f, dilate * fap::schema::iod(f), w as usize, h as usize)).collect();
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(Seq { name, fps, gt, frames, masks })
}

fn score(seq: &Seq, k: usize, img: &GrayImage) -> Score {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let a = Gray { width: w, height: h, data: img.as_raw() };
    let b = Gray { width: w, height: h, data: seq.frames[k].as_raw() };
    Score { psnr: psnr(&a, &b, &seq.masks[k]), ssim: ssim(&a, &b, &seq.masks[k]) }
}

fn mean(scores: &[Score]) -> Score {
    let n = scores.len().max(1) as f64;
    // PSNR is averaged in dB over frames with a finite value.
    let finite: Vec<f64> = scores.iter().map(|s| s.psnr).filter(|p| p.is_finite()).collect();
    Score {
        psnr: finite.iter().sum::<f64>() / finite.len().max(1) as f64,
        ssim: scores.iter().map(|s| s.ssim).sum::<f64>() / n,
    }
}

/// Texture-mode renders of `fcps` scored against the real frames 2..N.
fn score_model(seq: &Seq, neutral: &FcpSet, fcps: &[FcpSet], keyframe: &DynamicImage) -> Result<Score> {
    let (w, h) = seq.frames[0].dimensions();
    let model = FaceModel::from_neutral(neutral, w, h, Mode::Independent).context("building the model")?;
    let tex = Texture::from_image(keyframe);
    let opts = RenderOptions::default();
    let mut out = Vec::new();
    for (k, q) in fcps.iter().enumerate().skip(1) {
        let img = render::textured(&model.pose(q), model.neutral_mesh(), &tex, w, h, &opts);
        let grey = DynamicImage::ImageRgb8(img).to_luma8();
        out.push(score(seq, k, &grey));
    }
    Ok(mean(&out))
}

/// Our stream of the ground-truth FCPs at default settings.
struct Stream {
    decoded: Vec<FcpSet>,
    /// The neutral FCPs the stream header carries.
    neutral: FcpSet,
    keyframe: DynamicImage,
    /// Envelope bytes of the frame packets (payload included).
    packet_bytes: u64,
    /// Payload bytes only.
    payload_bytes: u64,
    /// The header and keyframe packets.
    header_bytes: u64,
}

fn encode_stream(seq: &Seq) -> Result<Stream> {
    let (w, h) = seq.frames[0].dimensions();
    // What `salam encode --keyframe` sends: the face region within the budget.
    let first = DynamicImage::ImageLuma8(seq.frames[0].clone());
    let blob =
        sender::keyframe::face_keyframe(&first, &seq.gt[0], sender::keyframe::KEYFRAME_BUDGET)?.encode();
    // The live encoder: these ratios were measured with it (conservative
    // beside the file encoder's look-ahead).
    let (packets, stats) = fap::clip::encode_clip(
        &fap::codec::Params::default(),
        &seq.gt,
        None,
        seq.fps,
        (w as u16, h as u16),
        Some(blob.clone()),
        fap::clip::Planner::Hold,
    );
    let header_bytes = packets
        .iter()
        .filter(|p| matches!(p, fap::packet::Packet::Header(_) | fap::packet::Packet::Keyframe(_)))
        .map(|p| p.encode().len() as u64)
        .sum();
    let neutral = seq.gt[0];
    let (_, frames) = fap::codec::decode_packets(&packets).context("decoding our own stream")?;
    if frames.len() != seq.gt.len() {
        bail!("{}: decoded {} frames of {}", seq.name, frames.len(), seq.gt.len());
    }
    // The texture the receiver builds from it.
    let keyframe = receiver::player::keyframe_canvas(&blob, w, h).context("keyframe")?;
    Ok(Stream {
        decoded: frames.into_iter().map(|f| f.fcps).collect(),
        neutral,
        keyframe,
        packet_bytes: stats.packet_bytes,
        payload_bytes: stats.payload_bytes,
        header_bytes,
    })
}

/// One H.264 encode: its sizes and its score.
#[derive(Debug, Clone)]
struct H264 {
    crf: u32,
    total_bytes: u64,
    /// Without the first (IDR) access unit, comparable to our frame packets.
    steady_bytes: u64,
    score: Score,
}

fn run_tool(cmd: &mut Command, what: &str) -> Result<Vec<u8>> {
    let out = cmd
        .stderr(Stdio::piped())
        .stdout(Stdio::piped())
        .output()
        .with_context(|| format!("cannot run {what}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        bail!("{what} failed: {}", err.lines().last().unwrap_or(""));
    }
    Ok(out.stdout)
}

fn h264(seq: &Seq, dir: &Path, crf: u32, preset: &str, tmp: &Path) -> Result<H264> {
    let n = seq.gt.len();
    let file = tmp.join(format!("{}-crf{crf}.264", seq.name));
    let pattern = dir.join("frames").join(format!("%06d.{}", ext_of(dir)?));
    run_tool(
        Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y", "-framerate"])
            .arg(format!("{}", seq.fps))
            .arg("-i")
            .arg(&pattern)
            .args([
                "-frames:v",
                &n.to_string(),
                "-c:v",
                "libx264",
                "-preset",
                preset,
                "-crf",
                &crf.to_string(),
            ])
            // Drop x264's SEI options banner: ~700 bytes that carry no picture.
            .args(["-pix_fmt", "yuv420p", "-bsf:v", "filter_units=remove_types=6", "-f", "h264"])
            .arg(&file),
        "ffmpeg (libx264 encode)",
    )?;
    let sizes = run_tool(
        Command::new("ffprobe")
            .args(["-v", "error", "-show_entries", "packet=size", "-of", "csv=p=0"])
            .arg(&file),
        "ffprobe",
    )?;
    let sizes: Vec<u64> =
        String::from_utf8_lossy(&sizes).lines().filter_map(|l| l.trim().parse().ok()).collect();
    let total_bytes = std::fs::metadata(&file)?.len();
    let steady_bytes = sizes.iter().skip(1).sum();
    let raw = run_tool(
        Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-i"])
            .arg(&file)
            .args(["-f", "rawvideo", "-pix_fmt", "gray", "-"]),
        "ffmpeg (decode)",
    )?;
    let (w, h) = seq.frames[0].dimensions();
    let fsz = (w * h) as usize;
    if raw.len() < fsz * n {
        bail!("{}: H.264 decode gave {} bytes, expected {}", seq.name, raw.len(), fsz * n);
    }
    let mut out = Vec::new();
    for k in 1..n {
        let img = GrayImage::from_raw(w, h, raw[k * fsz..(k + 1) * fsz].to_vec()).context("frame buffer")?;
        out.push(score(seq, k, &img));
    }
    let _ = std::fs::remove_file(&file);
    Ok(H264 { crf, total_bytes, steady_bytes, score: mean(&out) })
}

fn ext_of(dir: &Path) -> Result<&'static str> {
    for e in ["jpg", "png", "jpeg"] {
        if dir.join("frames").join(format!("000001.{e}")).is_file() {
            return Ok(e);
        }
    }
    bail!("{}: no frames/000001.jpg|png", dir.display())
}

/// The H.264 bytes needed for `target` SSIM: log-linear between the two
/// encodes that bracket it; `Err(bound)` when outside the tried range
/// (`Less` = even the smallest encode is better, so the need is at most it).
fn bytes_for_ssim(runs: &[H264], target: f64, steady: bool) -> (f64, std::cmp::Ordering) {
    let mut pts: Vec<(f64, f64)> = runs
        .iter()
        .map(|r| ((if steady { r.steady_bytes } else { r.total_bytes }) as f64, r.score.ssim))
        .collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (lo, hi) = (pts[0], pts[pts.len() - 1]);
    if target <= lo.1 {
        return (lo.0, std::cmp::Ordering::Less);
    }
    if target > hi.1 {
        return (hi.0, std::cmp::Ordering::Greater);
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if (a.1 <= target && target <= b.1) || (b.1 <= target && target <= a.1) {
            let t = if (b.1 - a.1).abs() < 1e-12 { 0.0 } else { (target - a.1) / (b.1 - a.1) };
            return ((a.0.ln() + t * (b.0.ln() - a.0.ln())).exp(), std::cmp::Ordering::Equal);
        }
    }
    (hi.0, std::cmp::Ordering::Greater)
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
    if !a.no_h264 {
        run_tool(Command::new("ffmpeg").arg("-version"), "ffmpeg (install it, or pass --no-h264)")?;
    }
    let tmp = std::env::temp_dir().join(format!("salam-fidelity-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let crfs = if a.no_h264 { vec![] } else { a.crf.clone() };
    let bar = indicatif::ProgressBar::new((dirs.len() * (2 + crfs.len())) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("fidelity {bar:40} {pos}/{len} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let mut rows = Vec::new();
    let mut table = String::from(
        "| sequence | frames | GT PSNR dB | GT SSIM | GT on JPEG key SSIM | stream PSNR dB | stream SSIM | payload kbit/s | envelope kbit/s | H.264 kbit/s at equal SSIM | ratio vs payload | ratio vs envelope | whole clip incl. keyframes |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for dir in &dirs {
        let seq = load_seq(dir, a.frames, a.dilate)?;
        bar.set_message(seq.name.clone());
        let n = seq.gt.len();
        let dur = n as f64 / seq.fps;
        let key = DynamicImage::ImageLuma8(seq.frames[0].clone());
        let gt_score = score_model(&seq, &seq.gt[0], &seq.gt, &key)?;
        bar.inc(1);
        let stream = encode_stream(&seq)?;
        let st_score = score_model(&seq, &stream.neutral, &stream.decoded, &stream.keyframe)?;
        // Ground-truth FCPs on the stream's JPEG keyframe: splits the stream's
        // loss into keyframe compression and FAP coding.
        let gtj_score = score_model(&seq, &seq.gt[0], &seq.gt, &stream.keyframe)?;
        bar.inc(1);
        let our_kbps = stream.packet_bytes as f64 * 8.0 / dur / 1000.0;
        let pay_kbps = stream.payload_bytes as f64 * 8.0 / dur / 1000.0;
        let mut runs = Vec::new();
        for &crf in &crfs {
            runs.push(h264(&seq, dir, crf, &a.preset, &tmp)?);
            bar.inc(1);
        }
        let mut row = json!({
            "sequence": seq.name, "frames": n, "fps": seq.fps,
            "gt": {"psnr": gt_score.psnr, "ssim": gt_score.ssim},
            "gt_jpeg_keyframe": {"psnr": gtj_score.psnr, "ssim": gtj_score.ssim},
            "stream": {"psnr": st_score.psnr, "ssim": st_score.ssim, "packet_bytes": stream.packet_bytes,
                       "payload_bytes": stream.payload_bytes, "header_bytes": stream.header_bytes, "payload_kbps": pay_kbps, "envelope_kbps": our_kbps},
        });
        let (mut h_kbps, mut ratio, mut ratio_env, mut ratio_all) =
            ("-".to_string(), "-".to_string(), "-".to_string(), "-".to_string());
        if !runs.is_empty() {
            let mark = |o: std::cmp::Ordering| match o {
                std::cmp::Ordering::Less => "≤ ",
                std::cmp::Ordering::Greater => "> ",
                std::cmp::Ordering::Equal => "",
            };
            let (steady, o1) = bytes_for_ssim(&runs, st_score.ssim, true);
            let (total, o2) = bytes_for_ssim(&runs, st_score.ssim, false);
            let r = steady / stream.payload_bytes.max(1) as f64;
            let r_env = steady / stream.packet_bytes.max(1) as f64;
            let r_all = total / (stream.packet_bytes + stream.header_bytes).max(1) as f64;
            h_kbps = format!("{}{:.1}", mark(o1), steady * 8.0 / dur / 1000.0);
            ratio = format!("{}{:.0}×", mark(o1), r);
            ratio_env = format!("{}{:.0}×", mark(o1), r_env);
            ratio_all = format!("{}{:.1}×", mark(o2), r_all);
            row["h264"] = json!(runs.iter().map(|r| json!({
                "crf": r.crf, "total_bytes": r.total_bytes, "steady_bytes": r.steady_bytes,
                "kbps": r.total_bytes as f64 * 8.0 / dur / 1000.0, "psnr": r.score.psnr, "ssim": r.score.ssim
            })).collect::<Vec<_>>());
            row["match"] = json!({"steady_bytes": steady, "bound": format!("{o1:?}"), "ratio_vs_payload": r, "ratio_vs_envelope": r_env,
                                  "total_bytes": total, "ratio_incl_keyframes": r_all});
        }
        table.push_str(&format!(
            "| {} | {} | {:.2} | {:.4} | {:.4} | {:.2} | {:.4} | {:.3} | {:.3} | {} | {} | {} | {} |\n",
            seq.name,
            n,
            gt_score.psnr,
            gt_score.ssim,
            gtj_score.ssim,
            st_score.psnr,
            st_score.ssim,
            pay_kbps,
            our_kbps,
            h_kbps,
            ratio,
            ratio_env,
            ratio_all
        ));
        rows.push(row);
    }
    bar.finish_and_clear();
    let _ = std::fs::remove_dir_all(&tmp);
    println!("{table}");
    if !crfs.is_empty() {
        println!("H.264 per CRF (kbit/s incl. IDR, SSIM):");
        for r in &rows {
            let runs = r["h264"].as_array().cloned().unwrap_or_default();
            let cells: Vec<String> = runs
                .iter()
                .map(|x| {
                    format!(
                        "crf{} {:.1}/{:.4}",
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::cmp::Ordering;

    fn run_(crf: u32, bytes: u64, ssim: f64) -> H264 {
        H264 { crf, total_bytes: bytes + 1000, steady_bytes: bytes, score: Score { psnr: 30.0, ssim } }
    }

    #[test]
    fn matching_interpolates_log_linearly_and_flags_bounds() {
        let runs = [run_(40, 1000, 0.80), run_(30, 4000, 0.90), run_(20, 16000, 0.96)];
        let (b, o) = bytes_for_ssim(&runs, 0.85, true);
        assert_eq!(o, Ordering::Equal);
        assert!((b - 2000.0).abs() < 1.0, "{b}");
        assert_eq!(bytes_for_ssim(&runs, 0.5, true), (1000.0, Ordering::Less));
        assert_eq!(bytes_for_ssim(&runs, 0.99, true), (16000.0, Ordering::Greater));
        assert!((bytes_for_ssim(&runs, 0.96, false).0 - 17000.0).abs() < 1e-6);
    }
}
