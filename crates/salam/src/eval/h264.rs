//! The H.264 baseline: the same grey frames through ffmpeg/libx264 at
//! several CRFs and frame sizes (a low-rate video call sends a smaller
//! picture: scale down, encode, decode, scale back up), each decode scored
//! over the face like our renders; then the cheapest encode that matches a
//! given SSIM.

use super::fidelity::{Frames, Score};
use super::report::{H264Match, H264Run};
use anyhow::{Context, Result, bail};
use image::GrayImage;
use std::io::Write as _;
use std::path::Path;
use std::process::{Command, Stdio};

/// Why the baseline cannot run here (None: ffmpeg and ffprobe with libx264 are on PATH).
pub fn unavailable() -> Option<String> {
    let ok = |tool: &str| {
        Command::new(tool).arg("-version").stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok()
    };
    if !ok("ffmpeg") || !ok("ffprobe") {
        return Some("ffmpeg/ffprobe not on PATH: no H.264 baseline (Debian: apt-get install ffmpeg)".into());
    }
    let enc = Command::new("ffmpeg").args(["-hide_banner", "-encoders"]).output();
    match enc {
        Ok(o) if String::from_utf8_lossy(&o.stdout).contains("libx264") => None,
        _ => Some("this ffmpeg has no libx264 encoder: no H.264 baseline".into()),
    }
}

/// Even dimensions (4:2:0 needs them) of `size` scaled by `scale`.
pub fn scaled_size((w, h): (u32, u32), scale: f64) -> (u32, u32) {
    let even = |v: u32| (((f64::from(v) * scale) / 2.0).round() as u32 * 2).max(2);
    (even(w), even(h))
}

fn run_tool(cmd: &mut Command, what: &str, stdin: Option<&[GrayImage]>) -> Result<Vec<u8>> {
    let mut child = cmd
        .stdin(if stdin.is_some() { Stdio::piped() } else { Stdio::null() })
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot run {what}"))?;
    // Feed stdin from a thread: ffmpeg writes while it reads.
    let feeder = stdin.zip(child.stdin.take()).map(|(frames, mut pipe)| {
        let raw: Vec<u8> = frames.iter().flat_map(|f| f.as_raw().iter().copied()).collect();
        std::thread::spawn(move || pipe.write_all(&raw))
    });
    let out = child.wait_with_output().with_context(|| format!("{what}: waiting"))?;
    if let Some(f) = feeder {
        // A broken pipe shows as ffmpeg's own failure below.
        let _ = f.join();
    }
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        bail!("{what} failed: {}", err.lines().last().unwrap_or("").trim());
    }
    Ok(out.stdout)
}

/// One encode of `frames` at `scale` and `crf`, scored over the face.
/// `tmp` holds the elementary stream while it is measured.
pub fn encode(frames: &Frames, fps: f64, scale: f64, crf: u32, preset: &str, tmp: &Path) -> Result<H264Run> {
    let (w, h) = frames.size();
    let (sw, sh) = scaled_size((w, h), scale);
    let n = frames.images.len();
    let file = tmp.join(format!("s{scale}-crf{crf}.264"));
    run_tool(
        Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "gray"])
            .args(["-s", &format!("{w}x{h}"), "-framerate", &format!("{fps}"), "-i", "-"])
            .args(["-vf", &format!("scale={sw}:{sh}:flags=bicubic"), "-c:v", "libx264", "-preset", preset])
            // One thread: x264's output then does not depend on the machine.
            .args(["-crf", &crf.to_string(), "-threads", "1", "-pix_fmt", "yuv420p"])
            // Drop x264's SEI options banner: ~700 bytes that carry no picture.
            .args(["-bsf:v", "filter_units=remove_types=6", "-f", "h264"])
            .arg(&file),
        "ffmpeg (libx264 encode)",
        Some(&frames.images),
    )?;
    let sizes = run_tool(
        Command::new("ffprobe")
            .args(["-v", "error", "-show_entries", "packet=size", "-of", "csv=p=0"])
            .arg(&file),
        "ffprobe",
        None,
    )?;
    let sizes: Vec<u64> =
        String::from_utf8_lossy(&sizes).lines().filter_map(|l| l.trim().parse().ok()).collect();
    let total_bytes = std::fs::metadata(&file).with_context(|| format!("{}", file.display()))?.len();
    let steady_bytes = sizes.iter().skip(1).sum();
    let raw = run_tool(
        Command::new("ffmpeg").args(["-hide_banner", "-loglevel", "error", "-i"]).arg(&file).args([
            "-vf",
            &format!("scale={w}:{h}:flags=bicubic"),
            "-f",
            "rawvideo",
            "-pix_fmt",
            "gray",
            "-",
        ]),
        "ffmpeg (H.264 decode)",
        None,
    )?;
    let _ = std::fs::remove_file(&file);
    let fsz = (w * h) as usize;
    if raw.len() < fsz * n {
        bail!("H.264 decode gave {} bytes, expected {}", raw.len(), fsz * n);
    }
    let pictures = (1..n).filter_map(|k| GrayImage::from_raw(w, h, raw[k * fsz..(k + 1) * fsz].to_vec()));
    let Score { psnr, ssim } = frames.score_from_second(pictures);
    let secs = n as f64 / fps.max(1e-9);
    let kbps = |b: u64| b as f64 * 8.0 / secs / 1000.0;
    Ok(H264Run {
        scale,
        width: sw,
        height: sh,
        crf,
        total_bytes,
        steady_bytes,
        kbps: kbps(total_bytes),
        steady_kbps: kbps(steady_bytes),
        ssim,
        psnr_db: psnr,
    })
}

/// How an interpolated rate relates to the encodes tried.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bound {
    /// Between two encodes.
    Interpolated,
    /// Even the cheapest encode was better: the need is at most this.
    AtMost,
    /// No encode was as good: the need is more than this.
    AboveRange,
}

impl Bound {
    /// The report's word for it.
    pub fn as_str(self) -> &'static str {
        match self {
            Bound::Interpolated => "interpolated",
            Bound::AtMost => "at_most",
            Bound::AboveRange => "above_range",
        }
    }
}

/// The rate (of `(rate, ssim)` points, one frame size) needed for `target`
/// SSIM: log-linear between the two encodes that bracket it.
pub fn rate_for_ssim(points: &[(f64, f64)], target: f64) -> Option<(f64, Bound)> {
    let mut pts: Vec<(f64, f64)> = points.iter().copied().filter(|p| p.0 > 0.0).collect();
    pts.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (lo, hi) = (*pts.first()?, *pts.last()?);
    if target <= lo.1 {
        return Some((lo.0, Bound::AtMost));
    }
    for w in pts.windows(2) {
        let (a, b) = (w[0], w[1]);
        if (a.1 <= target && target <= b.1) || (b.1 <= target && target <= a.1) {
            let t = if (b.1 - a.1).abs() < 1e-12 { 0.0 } else { (target - a.1) / (b.1 - a.1) };
            return Some(((a.0.ln() + t * (b.0.ln() - a.0.ln())).exp(), Bound::Interpolated));
        }
    }
    let best = pts.iter().copied().max_by(|a, b| a.1.total_cmp(&b.1)).unwrap_or(hi);
    Some((best.0, Bound::AboveRange))
}

/// The cheapest frame size's rate at `target` SSIM against `ours_kbps`:
/// `steady` compares without H.264's first IDR access unit.
pub fn cheapest_match(runs: &[H264Run], target: f64, ours_kbps: f64, steady: bool) -> Option<H264Match> {
    let mut scales: Vec<f64> = runs.iter().map(|r| r.scale).collect();
    scales.sort_by(f64::total_cmp);
    scales.dedup();
    let per_scale = scales.iter().filter_map(|&s| {
        let pts: Vec<(f64, f64)> = runs
            .iter()
            .filter(|r| r.scale == s)
            .map(|r| (if steady { r.steady_kbps } else { r.kbps }, r.ssim))
            .collect();
        rate_for_ssim(&pts, target).map(|(kbps, bound)| (s, kbps, bound))
    });
    // A size that reaches the target beats any that does not; then the cheapest.
    let best = per_scale.min_by(|a, b| {
        let reaches = |x: &(f64, f64, Bound)| x.2 == Bound::AboveRange;
        reaches(a).cmp(&reaches(b)).then(a.1.total_cmp(&b.1))
    })?;
    Some(H264Match {
        scale: best.0,
        h264_kbps: best.1,
        ours_kbps,
        ratio: best.1 / ours_kbps.max(1e-9),
        bound: best.2.as_str().into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(scale: f64, crf: u32, kbps: f64, ssim: f64) -> H264Run {
        H264Run {
            scale,
            width: 0,
            height: 0,
            crf,
            total_bytes: 0,
            steady_bytes: 0,
            kbps: kbps + 10.0,
            steady_kbps: kbps,
            ssim,
            psnr_db: 30.0,
        }
    }

    #[test]
    fn rate_interpolates_log_linearly_and_flags_bounds() {
        let pts = [(10.0, 0.80), (40.0, 0.90), (160.0, 0.96)];
        let (r, b) = rate_for_ssim(&pts, 0.85).unwrap();
        assert_eq!(b, Bound::Interpolated);
        assert!((r - 20.0).abs() < 1e-9, "{r}");
        assert_eq!(rate_for_ssim(&pts, 0.5), Some((10.0, Bound::AtMost)));
        assert_eq!(rate_for_ssim(&pts, 0.99), Some((160.0, Bound::AboveRange)));
        assert_eq!(rate_for_ssim(&[], 0.9), None);
    }

    #[test]
    fn cheapest_size_wins_and_sizes_that_reach_beat_those_that_do_not() {
        // Full size needs 40 kbit/s for 0.90, half size 20.
        let runs = [
            run(1.0, 30, 40.0, 0.90),
            run(1.0, 40, 10.0, 0.70),
            run(0.5, 30, 20.0, 0.90),
            run(0.5, 40, 5.0, 0.80),
            run(0.25, 20, 8.0, 0.85),
        ];
        let m = cheapest_match(&runs, 0.90, 2.0, true).unwrap();
        assert_eq!((m.scale, m.bound.as_str()), (0.5, "interpolated"));
        assert!((m.h264_kbps - 20.0).abs() < 1e-9 && (m.ratio - 10.0).abs() < 1e-9);
        // Whole-stream rates are the other column.
        let m = cheapest_match(&runs, 0.90, 2.0, false).unwrap();
        assert!((m.h264_kbps - 30.0).abs() < 1e-9);
        // Nothing reaches 0.99: the best encode, flagged.
        let m = cheapest_match(&runs, 0.99, 2.0, true).unwrap();
        assert_eq!(m.bound, "above_range");
    }

    #[test]
    fn scaled_sizes_are_even() {
        assert_eq!(scaled_size((640, 490), 1.0), (640, 490));
        assert_eq!(scaled_size((640, 490), 0.5), (320, 246));
        assert_eq!(scaled_size((511, 3), 0.25), (128, 2));
    }
}
