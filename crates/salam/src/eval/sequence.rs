//! Everything `salam eval` measures on one sequence, through the same
//! library calls `track`, `encode`, `send` and a viewer make: tracking
//! accuracy (file, live, paper), the two encoders' rates and error, the
//! rate–distortion curves, texture-mode fidelity, the H.264 baseline and
//! the picture strip.

use super::coding::{self, Clip, Coded};
use super::fidelity::{self, Frames};
use super::report::*;
use super::{h264, strip};
use anyhow::{Context, Result};
use fap::Tracks;
use fap::clip::Planner;
use fap::codec::{CodecHeader, Params};
use fap::schema::{FcpSet, Region, Schema};
use sender::{Method, TrackOptions};
use std::path::Path;
use std::time::Instant;
use train::eval::Reference;

/// Steps [`measure`] reports through its `tick`, for the progress bar.
pub fn steps(s: &Settings) -> usize {
    let h = if s.h264.available { s.h264.crfs.len() * s.h264.scales.len() } else { 0 };
    3 + 1 + s.qscales.len() + h + 1
}

fn clip_of(t: &Tracks, size: (u16, u16)) -> Clip<'_> {
    Clip { frames: &t.frames, confidence: t.confidence.as_deref(), fps: t.fps, size }
}

fn track(seq: &Path, method: Method, live: bool, limit: Option<usize>) -> Result<(Tracks, f64)> {
    let t0 = Instant::now();
    let opts = TrackOptions { method, live, max_frames: limit, ..TrackOptions::default() };
    let t = sender::track_sequence(seq, &opts, &mut |_, _| {})?;
    Ok((t.clone(), t.frames.len() as f64 / t0.elapsed().as_secs_f64().max(1e-9)))
}

/// The scored accuracy of `t`; regions whose points are all unscored are None.
pub fn accuracy(t: &[FcpSet], r: &Reference) -> Accuracy {
    let s = train::eval::score(t, r);
    let schema = Schema::get();
    let tracked = schema.tracked_indices();
    let region = |g: Region| {
        let scored = tracked.iter().any(|&i| schema.points[i].region == g && !r.unscored.contains(&(i + 1)));
        s.regions.iter().find(|(x, _)| *x == g).map(|(_, v)| *v).filter(|_| scored)
    };
    let failure_frames = (f64::from(s.failure_frac) * s.frames as f64).round() as usize;
    Accuracy {
        nme: s.mean_nme,
        final_nme: s.final_nme,
        scored_frames: s.frames,
        failure_frames,
        failure_pct: 100.0 * s.failure_frac,
        regions: Regions {
            mouth: region(Region::Mouth),
            eyes: region(Region::Eye),
            brows: region(Region::Brow),
            nose: region(Region::Nose),
        },
        per_frame: s.per_frame,
    }
}

/// Measures one sequence; `tick` is called after each step of [`steps`];
/// the strip goes to `out/strips/NAME.png`.
pub fn measure(seq: &Path, name: &str, s: &Settings, out: &Path, tick: &dyn Fn()) -> Result<SequenceResult> {
    let reference = train::eval::load_reference(seq)?;
    let reference_file = ["fcp_gt.json", "landmarks_ref.json"]
        .into_iter()
        .find(|f| reference.is_some() && seq.join(f).is_file())
        .map(String::from);
    let limit = s.frames_limit;
    let (tracks, _) = track(seq, Method::Default, false, limit)?;
    tick();
    let (live_tracks, live_fps) = track(seq, Method::Default, true, limit)?;
    tick();
    let (paper_tracks, _) = track(seq, Method::Paper, true, limit)?;
    tick();
    let score = |t: &Tracks| reference.as_ref().map(|r| accuracy(&t.frames, r));
    let tracking = Tracking {
        default: score(&tracks),
        live: score(&live_tracks),
        paper: score(&paper_tracks),
        live_frames_per_s: live_fps,
    };

    let n = tracks.frames.len();
    let fps = tracks.fps;
    // The face regions: the reference where it has the frame, else our track.
    let region_points: Vec<FcpSet> = (0..n)
        .map(|k| {
            reference.as_ref().and_then(|r| r.frames.get(k).copied().flatten()).unwrap_or(tracks.frames[k])
        })
        .collect();
    let frames = Frames::load(seq, &region_points, s.face_dilate_iod)?;
    let (w, h) = frames.size();
    let size = (w.min(65535) as u16, h.min(65535) as u16);
    let (file_clip, live_clip) = (clip_of(&tracks, size), clip_of(&live_tracks, size));
    let defaults = Params::default();
    let live_planner = Planner::live(fps);
    let coding = Coding {
        file: coding::code(&file_clip, &coding::file_params(&defaults), Planner::File, None)?.rates,
        live: coding::code(&live_clip, &defaults, live_planner, None)?.rates,
    };
    tick();

    // What a call sends for texture mode: the live stream with frame 1 (whole, colour) as keyframe.
    let blob = fidelity::keyframe_blob(seq, &live_tracks.frames[0])?;
    let secs = n as f64 / fps.max(1e-9);
    let kbps = |b: u64| b as f64 * 8.0 / secs / 1000.0;
    let mut qscale = Vec::new();
    let mut rendering = None;
    let mut default_stream: Option<Coded> = None;
    let mut qs = s.qscales.clone();
    if !qs.contains(&defaults.qscale) {
        qs.push(defaults.qscale);
    }
    for &q in &qs {
        let p = Params { qscale: q, ..defaults.clone() };
        let file = coding::code(&file_clip, &coding::file_params(&p), Planner::File, None)?;
        let live = coding::code(&live_clip, &p, live_planner, Some(blob.clone()))?;
        let neutral = CodecHeader::from_stream(&live.header).context("our own stream header")?.model.fcps;
        let player = fidelity::player(&neutral, (w, h), Some(&blob))?;
        let sc = fidelity::score_texture(&frames, &player, &live.decoded);
        let stream_bytes = coding::stream_bytes(&live.packets);
        if q == defaults.qscale {
            rendering = Some(Rendering {
                psnr_db: sc.psnr,
                ssim: sc.ssim,
                keyframe_bytes: blob.len() as u64,
                stream_bytes,
                payload_bytes: live.stats.payload_bytes,
            });
        }
        if s.qscales.contains(&q) {
            qscale.push(QscalePoint {
                qscale: q,
                file_payload_kbps: file.rates.payload_kbps,
                file_error_mean_pct_iod: file.rates.error_mean_pct_iod,
                live_payload_kbps: live.rates.payload_kbps,
                live_error_mean_pct_iod: live.rates.error_mean_pct_iod,
                live_stream_kbps: kbps(stream_bytes),
                ssim: sc.ssim,
                psnr_db: sc.psnr,
            });
            tick();
        }
        if q == defaults.qscale {
            default_stream = Some(live);
        }
    }
    let rendering = rendering.context("no default-qscale stream")?;
    let default_stream = default_stream.context("no default-qscale stream")?;

    let mut max_delay = Vec::new();
    for &ms in &s.max_delays_ms {
        let fpp = crate::cmd::send::frames_per_packet(ms, fps);
        let p = Params { frames_per_packet: fpp, ..defaults.clone() };
        let r = coding::code(&live_clip, &p, live_planner, None)?.rates;
        max_delay.push(DelayPoint {
            max_delay_ms: ms,
            frames_per_packet: fpp,
            payload_kbps: r.payload_kbps,
            envelope_kbps: r.envelope_kbps,
            wire_kbps: r.wire_kbps,
            messages: r.messages,
        });
    }

    let h264 = if s.h264.available {
        let tmp = std::env::temp_dir().join(format!("salam-eval-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        let mut runs = Vec::new();
        let result = (|| -> Result<()> {
            for &sc in &s.h264.scales {
                for &crf in &s.h264.crfs {
                    runs.push(h264::encode(&frames, fps, sc, crf, &s.h264.preset, &tmp)?);
                    tick();
                }
            }
            Ok(())
        })();
        let _ = std::fs::remove_dir_all(&tmp);
        result?;
        let vs_payload = h264::cheapest_match(&runs, rendering.ssim, kbps(rendering.payload_bytes), true);
        let vs_stream = h264::cheapest_match(&runs, rendering.ssim, kbps(rendering.stream_bytes), false);
        Some(H264 { runs, vs_payload, vs_stream })
    } else {
        None
    };

    let neutral =
        CodecHeader::from_stream(&default_stream.header).context("our own stream header")?.model.fcps;
    let cartoon = fidelity::player(&neutral, (w, h), None)?;
    let texture = fidelity::player(&neutral, (w, h), Some(&blob))?;
    let crop = strip::face_crop(&neutral, (w, h));
    let img = strip::strip(&frames.images, &default_stream.decoded, &cartoon, &texture, crop);
    let rel = format!("strips/{name}.png");
    let path = out.join(&rel);
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
    }
    img.save(&path).with_context(|| format!("cannot write {}", path.display()))?;
    tick();

    Ok(SequenceResult {
        frames: n,
        fps,
        width: w,
        height: h,
        reference: reference_file,
        unscored_points: reference.as_ref().map(|r| r.unscored.clone()).unwrap_or_default(),
        tracking,
        coding,
        rd: RateDistortion { qscale, max_delay },
        rendering,
        h264,
        strip_png: rel,
    })
}
