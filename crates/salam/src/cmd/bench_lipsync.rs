//! `salam bench lipsync`: do lips and voice still agree after coding? On
//! every clip whose sound is speech (its meta.json says so), the lag of the
//! peak cross-correlation between the mouth opening and the voice's energy
//! envelope, on the source (reference points + audio.wav) and on what a
//! viewer decodes (the live encoder of a call at --max-delay 100, and the
//! Opus voice). Equal lags within a frame mean the coding moved neither.

use anyhow::Context;
use serde_json::json;
use std::path::{Path, PathBuf};

/// Arguments of `salam bench lipsync`.
#[derive(clap::Args)]
pub struct Args {
    /// Data folders (their real/ clips) or clip folders; clips without speech are left out.
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Largest lag searched either way, ms.
    #[arg(long, default_value_t = 400.0)]
    max_lag_ms: f64,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Measure this recorded stream (`salam call --record`) of the one clip
    /// given, instead of coding the clip's reference points: the whole call
    /// (tracking, live coding, the voice as sent) against the source.
    #[arg(long, value_name = "FILE.salam")]
    stream: Option<PathBuf>,
}

/// One clip's lags, in frames (positive: the mouth follows the voice).
pub struct LipSync {
    /// Clip folder name.
    pub clip: String,
    /// Frame rate (a frame is the unit of the lags).
    pub fps: f64,
    /// Lag on the reference points and audio.wav.
    pub source_lag: i32,
    /// Its correlation.
    pub source_r: f64,
    /// Lag on the decoded points and the decoded voice.
    pub decoded_lag: i32,
    /// Its correlation.
    pub decoded_r: f64,
}

/// Whether a clip's meta.json says its audio.wav is speech.
fn has_speech(clip: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(clip.join("meta.json")) else { return false };
    let meta: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    clip.join("audio.wav").is_file()
        && clip.join("landmarks_ref.json").is_file()
        && meta["audio"].as_str().is_some_and(|a| a.to_ascii_lowercase().contains("speech"))
}

/// The clips with speech under `inputs` (a data folder's real/, or clip folders), sorted.
pub fn speech_clips(inputs: &[PathBuf]) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for i in inputs {
        if i.join("meta.json").is_file() {
            out.push(i.clone());
            continue;
        }
        let dir = if i.join("real").is_dir() { i.join("real") } else { i.clone() };
        if let Ok(rd) = std::fs::read_dir(&dir) {
            out.extend(rd.filter_map(|e| e.ok().map(|e| e.path())).filter(|p| p.is_dir()));
        }
    }
    out.retain(|c| has_speech(c));
    out.sort();
    out.dedup();
    out
}

/// RMS of the samples in each frame's span (frame k: [k/fps, (k+1)/fps) s).
fn envelope(pcm: &[i16], rate: u32, fps: f64, frames: usize) -> Vec<f64> {
    (0..frames)
        .map(|k| {
            let a = ((k as f64 / fps * f64::from(rate)) as usize).min(pcm.len());
            let b = (((k + 1) as f64 / fps * f64::from(rate)) as usize).min(pcm.len());
            let e: f64 = pcm[a..b].iter().map(|&v| f64::from(v).powi(2)).sum();
            (e / (b - a).max(1) as f64).sqrt()
        })
        .collect()
}

/// Pearson correlation of `x[t + lag]` with `y[t]` over the overlap.
fn corr_at(x: &[f64], y: &[f64], lag: i32) -> f64 {
    let n = x.len().min(y.len()) as i32;
    let pairs: Vec<(f64, f64)> = (0..n)
        .filter(|&t| t + lag >= 0 && t + lag < n)
        .map(|t| (x[(t + lag) as usize], y[t as usize]))
        .collect();
    let m = pairs.len() as f64;
    if m < 2.0 {
        return 0.0;
    }
    let (mx, my) = (pairs.iter().map(|p| p.0).sum::<f64>() / m, pairs.iter().map(|p| p.1).sum::<f64>() / m);
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for (a, b) in &pairs {
        sxy += (a - mx) * (b - my);
        sxx += (a - mx).powi(2);
        syy += (b - my).powi(2);
    }
    if sxx <= 0.0 || syy <= 0.0 { 0.0 } else { sxy / (sxx * syy).sqrt() }
}

/// The lag in -max..=max with the largest correlation, and that correlation.
pub fn peak_lag(mouth: &[f64], energy: &[f64], max: i32) -> (i32, f64) {
    (-max..=max)
        .map(|l| (l, corr_at(mouth, energy, l)))
        .fold((0, f64::NEG_INFINITY), |best, c| if c.1 > best.1 { c } else { best })
}

fn opening(frames: &[fap::FcpSet]) -> Vec<f64> {
    let t = fap::tracks::Tracks { fps: 25.0, frames: frames.to_vec(), confidence: None, size: None };
    super::lips::lip_curves(&t).1.into_iter().map(f64::from).collect()
}

/// The decoded faces of `packets` by frame number (a frame not sent holds
/// the one before), and the decoded voice.
fn decode(packets: &[fap::packet::Packet]) -> anyhow::Result<(Vec<fap::FcpSet>, Vec<i16>, u32)> {
    let (_, decoded) = fap::codec::decode_packets(packets).context("decoding the stream")?;
    let mut faces: Vec<fap::FcpSet> = Vec::new();
    for d in &decoded {
        let i = d.index as usize;
        while faces.len() < i {
            let last = faces.last().copied().unwrap_or(d.fcps);
            faces.push(last);
        }
        faces.truncate(i);
        faces.push(d.fcps);
    }
    let (fmt, aps) = voice::audio_of(packets).context("the stream has no voice")?;
    Ok((faces, voice::decode_packets(&fmt, aps)?, fmt.sample_rate))
}

/// Measures one clip: source lag, and the lag after coding as a call does
/// (or in `stream`, a recording of the clip sent by `salam call`).
pub fn measure(clip: &Path, max_lag_ms: f64, stream: Option<&Path>) -> anyhow::Result<LipSync> {
    let input = super::encode::load_json(&clip.join("landmarks_ref.json"), None)?;
    let fps = input.fps;
    let pcm = voice::read_wav(&clip.join("audio.wav"))?;
    let n = input.frames.len();
    let max = (max_lag_ms / 1000.0 * fps).round() as i32;
    let (source_lag, source_r) =
        peak_lag(&opening(&input.frames), &envelope(&pcm, voice::SAMPLE_RATE, fps, n), max);
    let packets = match stream {
        Some(f) => {
            let bytes = std::fs::read(f).with_context(|| format!("{}: cannot read", f.display()))?;
            fap::container::read(&bytes).with_context(|| format!("{}", f.display()))?
        }
        None => code_like_a_call(&input, &pcm)?,
    };
    let (faces, voice_pcm, rate) = decode(&packets)?;
    let (decoded_lag, decoded_r) =
        peak_lag(&opening(&faces), &envelope(&voice_pcm, rate, fps, faces.len()), max);
    let clip_name = clip.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(LipSync { clip: clip_name, fps, source_lag, source_r, decoded_lag, decoded_r })
}

/// The clip's reference points and voice coded as `salam call` codes them:
/// the live planner, 100 ms batches, 6 kbit/s Opus.
fn code_like_a_call(input: &super::encode::Input, pcm: &[i16]) -> anyhow::Result<Vec<fap::packet::Packet>> {
    let fps = input.fps;
    let params = fap::codec::Params {
        frames_per_packet: super::send::frames_per_packet(100.0, fps),
        ..fap::codec::Params::default()
    };
    let (packets, _) = fap::clip::encode_clip(
        &params,
        &input.frames,
        input.confidence.as_deref(),
        fps,
        (input.width, input.height),
        None,
        fap::clip::Planner::live(fps),
    );
    let audio = voice::encode_pcm(pcm, voice::DEFAULT_BITRATE)?;
    Ok(voice::interleave(packets, audio, voice::format()))
}

/// Runs `salam bench lipsync`.
pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(args.max_lag_ms > 0.0 && args.max_lag_ms.is_finite(), "--max-lag-ms must be positive");
    let clips = speech_clips(&args.inputs);
    anyhow::ensure!(
        !clips.is_empty(),
        "no clip with speech (meta.json \"audio\" and audio.wav) under the inputs"
    );
    anyhow::ensure!(
        args.stream.is_none() || clips.len() == 1,
        "--stream is the recording of one clip: give that clip's folder alone"
    );
    let mut rows = Vec::new();
    for c in &clips {
        rows.push(
            measure(c, args.max_lag_ms, args.stream.as_deref())
                .with_context(|| format!("{}", c.display()))?,
        );
    }
    if args.json {
        let v: Vec<_> = rows
            .iter()
            .map(|r| {
                json!({"clip": r.clip, "fps": r.fps, "source_lag_frames": r.source_lag, "source_r": r.source_r,
                "decoded_lag_frames": r.decoded_lag, "decoded_r": r.decoded_r})
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&json!({ "clips": v }))?);
        return Ok(());
    }
    println!("| clip | fps | source lag (frames) | r | decoded lag (frames) | r | difference |");
    println!("|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} | {:.2} | {} | {:.2} | {} |",
            r.clip,
            r.fps,
            r.source_lag,
            r.source_r,
            r.decoded_lag,
            r.decoded_r,
            r.decoded_lag - r.source_lag
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::peak_lag;

    #[test]
    fn finds_a_known_shift() {
        let e: Vec<f64> = (0..200).map(|t| ((t as f64) * 0.37).sin() + ((t as f64) * 0.11).cos()).collect();
        // The mouth 3 frames after the voice.
        let m: Vec<f64> = (0..200).map(|t| if t >= 3 { e[t - 3] } else { 0.0 }).collect();
        assert_eq!(peak_lag(&m, &e, 10).0, 3);
        assert_eq!(peak_lag(&e, &m, 10).0, -3);
    }
}
