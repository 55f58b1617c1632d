//! `salam bench wire`: what a call costs on the link, per clip — payload,
//! envelope, whole `.salam` file and wire kbit/s (websocket + TCP/IPv4 +
//! Ethernet headers, [`WIRE_OVERHEAD_BYTES`] per message),
//! for the file encoder and the live one at each look-ahead, and the wire
//! rate of the live encoder (default look-ahead) at each `--max-delay`; for
//! clips with an `audio.wav`, face only, voice only and both at each
//! `--max-delay` and `--opus-kbps`, messages grouped as `salam send` groups
//! them (an audio packet waits up to --max-delay for the packet behind it). Input: each clip's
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
    /// Opus rates (kbit/s) for the voice rows (clips with an audio.wav).
    #[arg(long, value_delimiter = ',', default_value = "6,8,10")]
    opus_kbps: Vec<f64>,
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

/// One packet as `salam send` would send it: when it is ready (µs after
/// the epoch), its bytes, and whether it is audio (which may wait for the
/// packet behind it).
#[derive(Clone, Copy)]
struct Item {
    t: f64,
    bytes: u64,
    audio: bool,
}

/// The face's frame packets and keep-alives: ready at their last frame's time.
fn face_items(packets: &[fap::packet::Packet], fps: f64) -> Vec<Item> {
    use fap::packet::{Packet, Start};
    let mut next = 0u32;
    let mut out = vec![];
    for p in packets {
        let last = match p {
            Packet::Frame(f) => {
                let first = match f.start {
                    Start::Intra(i) => i,
                    Start::After(k) => next.saturating_add(k),
                };
                next = first.saturating_add(u32::from(f.count));
                next - 1
            }
            Packet::KeepAlive { next: n, .. } => {
                next = *n;
                n.saturating_sub(1)
            }
            _ => continue,
        };
        out.push(Item { t: f64::from(last) * 1e6 / fps, bytes: p.encode().len() as u64, audio: false });
    }
    out
}

/// The voice's packets: ready when their frame's last sample is captured.
fn voice_items(audio: &[fap::packet::AudioPacket]) -> Vec<Item> {
    let f = voice::format();
    audio
        .iter()
        .map(|a| Item {
            t: (f64::from(a.index) + 1.0) * f64::from(f.frame_us),
            bytes: fap::packet::Packet::Audio(a.clone()).encode().len() as u64,
            audio: true,
        })
        .collect()
}

/// Bytes and messages on the link: a face packet is a message (with the
/// audio waiting before it); audio waits up to `max_delay_us` after the
/// first audio packet of a message for the packets behind it (client::publish).
fn wire_of(mut items: Vec<Item>, max_delay_us: f64) -> (u64, u64) {
    items.sort_by(|a, b| a.t.total_cmp(&b.t).then(b.audio.cmp(&a.audio)));
    let (mut bytes, mut messages, mut i) = (0u64, 0u64, 0usize);
    while i < items.len() {
        let t0 = items[i].t;
        messages += 1;
        bytes += items[i].bytes;
        let mut open = items[i].audio;
        i += 1;
        while open && i < items.len() && items[i].t <= t0 + max_delay_us + 1e-6 {
            bytes += items[i].bytes;
            open = items[i].audio;
            i += 1;
        }
    }
    (bytes, messages)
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
    let mut voice_rows: Vec<Value> = vec![];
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
        let mut face_at = vec![];
        for &ms in &a.max_delay {
            let fpp = super::send::frames_per_packet(ms, input.fps);
            let q = Params { frames_per_packet: fpp, ..Params::default() };
            delays.push((ms, run_one(&input, Planner::live(input.fps), &q).with_context(|| name.clone())?));
            let clip = Clip {
                frames: &input.frames,
                confidence: input.confidence.as_deref(),
                fps: input.fps,
                size: (input.width, input.height),
            };
            let coded = code(&clip, &q, Planner::live(input.fps), None).with_context(|| name.clone())?;
            face_at.push((ms, face_items(&coded.packets, input.fps)));
        }
        let wav = d.join("audio.wav");
        if wav.is_file() {
            let pcm = voice::read_wav(&wav).with_context(|| name.clone())?;
            let secs = input.frames.len() as f64 / input.fps;
            let kbps = |(b, m): (u64, u64)| (b + WIRE_OVERHEAD_BYTES * m) as f64 * 8.0 / secs / 1000.0;
            for &rate in &a.opus_kbps {
                let audio = voice::encode_pcm(&pcm, (rate * 1000.0).round() as i32)?;
                let opus: usize = audio.iter().map(|p| p.data.len()).sum();
                for (ms, face) in &face_at {
                    let v = voice_items(&audio);
                    let us = ms * 1000.0;
                    voice_rows.push(json!({"clip": name, "opus_kbps": rate, "max_delay_ms": ms,
                        "opus_payload_kbps": opus as f64 * 8.0 / secs / 1000.0, "audio_packets": audio.len(),
                        "face_wire_kbps": kbps(wire_of(face.clone(), us)),
                        "voice_wire_kbps": kbps(wire_of(v.clone(), us)),
                        "both_wire_kbps": kbps(wire_of([face.clone(), v].concat(), us)),
                        "both_messages_per_s": wire_of([face.clone(), voice_items(&audio)].concat(), us).1 as f64 / secs}));
                }
            }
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
        println!("{}", json!({"wire_overhead_bytes": WIRE_OVERHEAD_BYTES, "clips": v, "voice": voice_rows}));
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
    if !voice_rows.is_empty() {
        println!(
            "\nFace and voice on the wire (clips with audio.wav; live face encoder, Opus in 60 ms frames, silence not sent; +{} B per message): kbit/s",
            WIRE_OVERHEAD_BYTES
        );
        println!(
            "| clip | Opus kbit/s (payload) | --max-delay | face only | voice only | face + voice | messages/s |"
        );
        println!("|---|---|---|---|---|---|---|");
        for r in &voice_rows {
            let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
            println!(
                "| {} | {} ({:.2}) | {} ms | {:.2} | {:.2} | {:.2} | {:.1} |",
                r["clip"].as_str().unwrap_or("?"),
                f("opus_kbps"),
                f("opus_payload_kbps"),
                f("max_delay_ms"),
                f("face_wire_kbps"),
                f("voice_wire_kbps"),
                f("both_wire_kbps"),
                f("both_messages_per_s")
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn it(t: f64, bytes: u64, audio: bool) -> Item {
        Item { t, bytes, audio }
    }

    #[test]
    fn audio_waits_for_the_next_packet_within_the_delay() {
        // Audio at 60 and 120 ms, face at 80 and 200 ms.
        let items = vec![it(60e3, 10, true), it(80e3, 5, false), it(120e3, 10, true), it(200e3, 5, false)];
        assert_eq!(wire_of(items.clone(), 0.0), (30, 4), "no delay: each its own message");
        // 100 ms: audio 60 joins face 80; audio 120 waits till 220 and takes face 200.
        assert_eq!(wire_of(items.clone(), 100e3), (30, 2));
        // 50 ms: audio 60 joins face 80 (20 ms later); audio 120 goes alone at 170.
        assert_eq!(wire_of(items, 50e3), (30, 3));
        // Audio after audio within the window shares too; a face packet closes the message.
        let v = vec![it(60e3, 1, true), it(120e3, 1, true), it(130e3, 1, false), it(140e3, 1, false)];
        assert_eq!(wire_of(v, 100e3).1, 2);
    }
}
