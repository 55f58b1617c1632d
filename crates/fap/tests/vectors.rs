//! Golden streams in `proto/vectors/`: every `NAME.salam` there must decode
//! to exactly the FAP values in `NAME.json` (FCPs within 1e-3 px, the JSON's
//! rounding). The JS decoder is checked against the same files.
//!
//! Regenerate (after a deliberate bitstream change, with a version bump):
//! `SALAM_REGEN_VECTORS=1 cargo test -p fap --test vectors`.

use fap::codec::{DecodedFrame, Encoder, Params, decode_packets};
use fap::faps::FAP_SLOTS;
use fap::packet::{Packet, Start};
use serde_json::{Value, json};
use std::path::PathBuf;

const NAMES: [&str; 6] = [
    "sample_default",
    "sample_q16_k5_intra",
    "short_lost_keyframe",
    "still_skip_keepalive",
    "voice_short",
    "patches_short",
];

/// Vectors of envelope format 2 (written before the voice, kept as they are:
/// old streams must still decode). Regenerating writes only the others.
const FORMAT2: [&str; 4] =
    ["sample_default", "sample_q16_k5_intra", "short_lost_keyframe", "still_skip_keepalive"];

/// The voice vector's audio format: 16 kHz mono Opus in 60 ms frames.
const VOICE: fap::packet::AudioFormat = fap::packet::AudioFormat {
    codec: fap::packet::AUDIO_CODEC_OPUS,
    sample_rate: 16000,
    channels: 1,
    frame_us: 60_000,
};

/// Filler "Opus" bytes for audio frame `n` (decoders of the envelope only pass
/// them on): n + i mod 251, 20–59 bytes; 200 bytes for frame 5 (a 2-byte
/// length varint).
fn voice_data(n: u32) -> Vec<u8> {
    let len = if n == 5 { 200 } else { 20 + (n * 7) % 40 };
    (0..len).map(|i| ((n + i) % 251) as u8).collect()
}

/// The patches of `patches_short` sent after frame `i`: a mouth patch, an eye
/// patch, then the mouth's slot again (a replacement), with synthetic
/// samples (a gradient with texture: decoders only reproduce them).
fn vector_patches(i: usize) -> Vec<Packet> {
    use fap::patch::{Patch, PatchRegion};
    let grid = |w: usize, h: usize, seed: usize| -> Vec<u8> {
        (0..w * h).map(|k| ((k % w) * 11 + (k / w) * 6 + (k * 7919 + seed) % 23) as u8).collect()
    };
    let p = match i {
        4 => Patch::code(
            0,
            PatchRegion::Mouth,
            4,
            vec![(51, 12), (52, -340), (53, 25)],
            [280, 300],
            [16, 10],
            8,
            6,
            &grid(16, 10, 1),
        ),
        10 => Patch::code(
            1,
            PatchRegion::LeftEye,
            10,
            vec![(19, 410), (21, -60)],
            [-3, 180],
            [12, 6],
            6,
            10,
            &grid(12, 6, 2),
        ),
        20 => Patch::code(0, PatchRegion::Mouth, 20, vec![], [281, 299], [9, 7], 12, 1, &grid(9, 7, 3)),
        _ => None,
    };
    p.map(Packet::Patch).into_iter().collect()
}

/// Epoch of the vectors' streams (µs since the Unix epoch).
const EPOCH: u64 = 1_700_000_000_000_000;

fn dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../proto/vectors"))
}

mod common;
use common::sample;

fn make(name: &str) -> Vec<Packet> {
    let sample = sample();
    let mut frames = sample.clone();
    let (params, n, key, lost, intra_at) = match name {
        "sample_default" => (Params::default(), frames.len(), None, None, None),
        "sample_q16_k5_intra" => (
            Params { qscale: 16, frames_per_packet: 5, keyint: 30, ..Params::default() },
            frames.len(),
            None,
            None,
            Some(47),
        ),
        "short_lost_keyframe" => (
            Params { frames_per_packet: 3, ..Params::default() },
            20,
            // A keyframe blob in two pieces: a rectangle, then "JPEG" bytes
            // (any bytes here: decoders only pass them on).
            Some(
                fap::packet::KeyframeImage {
                    rect: [180, 90, 300, 360],
                    jpeg: (0..1500u32).map(|i| (i % 251) as u8).collect(),
                }
                .encode(),
            ),
            Some(9usize),
            None,
        ),
        "voice_short" | "patches_short" => {
            (Params { frames_per_packet: 3, ..Params::default() }, 30, None, None, None)
        }
        _ => {
            // A face that holds still for 60 frames (2.4 s): skipped frames, a
            // keep-alive, a skip past the 4-bit field, then motion again.
            frames = sample[..30].to_vec();
            frames.extend(std::iter::repeat_n(sample[29], 60));
            frames.extend_from_slice(&sample[30..60]);
            (Params { keyint: 100, ..Params::default() }, frames.len(), None, None, None)
        }
    };
    let voice = name == "voice_short";
    let mut enc =
        Encoder::new(params, &frames[0], 25.0, 640, 490).with_epoch(EPOCH).with_audio(voice.then_some(VOICE));
    let mut pk = vec![enc.header()];
    // Voice: 60 ms frames beside 40 ms face frames, each sent once its last
    // sample is in (frame n at the face frame after (n + 1)·60 ms); frames
    // 8–10 are silence (not sent), frame 13 is lost, and the stream's last
    // frame (19: 1.2 s = 30 face frames) goes with the end.
    let mut audio = (0..20u32).filter(|n| !(8..=10).contains(n) && *n != 13).peekable();
    if let Some(k) = key {
        pk.extend(fap::packet::keyframe_packets(&k, 1024));
    }
    for (i, f) in frames.iter().take(n).enumerate() {
        if intra_at == Some(i) {
            enc.request_intra();
        }
        let conf = if lost == Some(i) { [0.0; 29] } else { [1.0; 29] };
        while voice && audio.peek().is_some_and(|&a| (a as usize + 1) * 60 <= i * 40) {
            let index = audio.next().unwrap_or_default();
            pk.push(Packet::Audio(fap::packet::AudioPacket { index, data: voice_data(index) }));
        }
        pk.extend(enc.push(f, Some(&conf), EPOCH + i as u64 * 40_000));
        if name == "patches_short" {
            pk.extend(vector_patches(i));
        }
    }
    for index in audio {
        pk.push(Packet::Audio(fap::packet::AudioPacket { index, data: voice_data(index) }));
    }
    pk.extend(enc.finish());
    pk
}

/// The envelope of every packet, as a decoder should read it.
fn packets_json(pk: &[Packet]) -> Value {
    let v: Vec<Value> = pk
        .iter()
        .map(|p| match p {
            Packet::Header(h) => {
                let mut v = json!({"type": "header", "fps": h.fps, "width": h.width, "height": h.height,
                    "epoch_us": h.epoch_us, "codec_len": h.codec.len()});
                if let Some(a) = h.audio {
                    v["audio"] = json!({"codec": a.codec, "sample_rate": a.sample_rate,
                        "channels": a.channels, "frame_us": a.frame_us});
                }
                v
            }
            Packet::Audio(a) => json!({"type": "audio", "index": a.index, "len": a.data.len(),
                "sum": a.data.iter().map(|&b| u32::from(b)).sum::<u32>()}),
            Packet::Frame(f) => {
                let (intra, at) = match f.start {
                    Start::Intra(i) => (true, json!({"index": i})),
                    Start::After(s) => (false, json!({"skip": s})),
                };
                json!({"type": "frame", "seq": f.seq, "intra": intra, "start": at, "face_lost": f.face_lost,
                    "count": f.count, "payload_len": f.payload.len()})
            }
            Packet::Keyframe(k) => {
                json!({"type": "keyframe", "total": k.total, "offset": k.offset, "len": k.data.len()})
            }
            Packet::KeepAlive { seq, next } => json!({"type": "keepalive", "seq": seq, "next": next}),
            Packet::Patch(p) => json!({"type": "patch", "slot": p.slot, "region": p.region as u8,
                "frame": p.frame, "key": p.key, "origin": p.origin, "size": p.size, "pitch": p.pitch,
                "step": p.step, "data_len": p.data.len(), "pixels": p.pixels().unwrap_or_default()}),
            Packet::End { seq, frames } => json!({"type": "end", "seq": seq, "frames": frames}),
        })
        .collect();
    Value::Array(v)
}

fn to_json(frames: &[DecodedFrame]) -> Value {
    let r = |v: f32| (f64::from(v) * 1000.0).round() / 1000.0;
    let fr: Vec<Value> = frames
        .iter()
        .map(|d| {
            let faps: serde_json::Map<String, Value> = (1..FAP_SLOTS)
                .filter(|&k| d.faps.values[k] != 0)
                .map(|k| (k.to_string(), json!(d.faps.values[k])))
                .collect();
            let fcps: Vec<Value> = d.fcps.iter().map(|p| json!([r(p[0]), r(p[1])])).collect();
            json!({"index": d.index, "face_lost": d.face_lost, "faps": faps, "fcps": fcps})
        })
        .collect();
    json!({"note": "decoded values of the .salam file of the same name (one per frame number, held frames included); FAPs not listed are 0", "frames": fr})
}

#[test]
fn golden_vectors_decode_to_the_stored_values() {
    let d = dir();
    if std::env::var_os("SALAM_REGEN_VECTORS").is_some() {
        std::fs::create_dir_all(&d).unwrap();
        for name in NAMES.iter().filter(|n| !FORMAT2.contains(n)) {
            let pk = make(name);
            let (_, frames) = decode_packets(&pk).unwrap();
            std::fs::write(d.join(format!("{name}.salam")), fap::container::write(&pk)).unwrap();
            // One frame per line: small, and diffs show which frame changed.
            let v = to_json(&frames);
            let line = |a: &Value| {
                a.as_array().unwrap().iter().map(|f| f.to_string()).collect::<Vec<_>>().join(",\n")
            };
            let text = format!(
                "{{\"note\":{},\"packets\":[\n{}\n],\"frames\":[\n{}\n]}}\n",
                v["note"],
                line(&packets_json(&pk)),
                line(&v["frames"])
            );
            std::fs::write(d.join(format!("{name}.json")), text).unwrap();
        }
    }
    for name in NAMES {
        let bytes = std::fs::read(d.join(format!("{name}.salam"))).unwrap();
        let want: Value =
            serde_json::from_str(&std::fs::read_to_string(d.join(format!("{name}.json"))).unwrap()).unwrap();
        let pk = fap::container::read(&bytes).unwrap();
        assert_eq!(packets_json(&pk), want["packets"], "{name}: envelopes");
        let (_, frames) = decode_packets(&pk).unwrap();
        let got = to_json(&frames);
        let (g, w) = (got["frames"].as_array().unwrap(), want["frames"].as_array().unwrap());
        assert_eq!(g.len(), w.len(), "{name}: frame count");
        for (a, b) in g.iter().zip(w) {
            assert_eq!(a["index"], b["index"], "{name}");
            assert_eq!(a["face_lost"], b["face_lost"], "{name} frame {}", a["index"]);
            assert_eq!(a["faps"], b["faps"], "{name} frame {}", a["index"]);
            for (p, q) in a["fcps"].as_array().unwrap().iter().zip(b["fcps"].as_array().unwrap()) {
                for k in 0..2 {
                    let (x, y) = (p[k].as_f64().unwrap(), q[k].as_f64().unwrap());
                    assert!((x - y).abs() <= 1.5e-3, "{name} frame {}: {x} vs {y}", a["index"]);
                }
            }
        }
    }
}

fn read(name: &str) -> Vec<Packet> {
    fap::container::read(&std::fs::read(dir().join(format!("{name}.salam"))).unwrap()).unwrap()
}

#[test]
fn vectors_cover_what_they_claim() {
    let pk = read("short_lost_keyframe");
    let blob = fap::packet::keyframe(&pk).unwrap();
    let image = fap::packet::KeyframeImage::decode(&blob).unwrap();
    assert_eq!((image.rect, image.jpeg.len()), ([180, 90, 300, 360], 1500));
    assert_eq!(pk.iter().filter(|p| matches!(p, Packet::Keyframe(_))).count(), 2);
    let (_, frames) = decode_packets(&pk).unwrap();
    assert!(frames[9].face_lost && !frames[8].face_lost);
    let intra: Vec<u32> = read("sample_q16_k5_intra")
        .iter()
        .filter_map(|p| match p {
            Packet::Frame(f) => match f.start {
                Start::Intra(i) => Some(i),
                Start::After(_) => None,
            },
            _ => None,
        })
        .collect();
    assert_eq!(intra, vec![0, 30, 47, 77]);
    let pk = read("still_skip_keepalive");
    assert!(pk.iter().any(|p| matches!(p, Packet::KeepAlive { .. })));
    assert!(
        pk.iter().any(|p| matches!(p, Packet::Frame(f) if matches!(f.start, Start::After(s) if s >= 15)))
    );
    assert_eq!(decode_packets(&pk).unwrap().1.len(), 120);
    // The format-2 vectors are of format 2; the voice one is of format 3 and has
    // its audio packets, each as made, with the gaps of silence and loss.
    for name in FORMAT2 {
        assert_eq!(std::fs::read(dir().join(format!("{name}.salam"))).unwrap()[5], 2, "{name}");
    }
    let bytes = std::fs::read(dir().join("voice_short.salam")).unwrap();
    assert_eq!(bytes[5], 3);
    let pk = read("voice_short");
    let Packet::Header(h) = &pk[0] else { panic!("header first") };
    assert_eq!(h.audio, Some(VOICE));
    let audio: Vec<(u32, Vec<u8>)> = pk
        .iter()
        .filter_map(|p| match p {
            Packet::Audio(a) => Some((a.index, a.data.clone())),
            _ => None,
        })
        .collect();
    let want: Vec<u32> = (0..20).filter(|n| !(8..=10).contains(n) && *n != 13).collect();
    assert_eq!(audio.iter().map(|a| a.0).collect::<Vec<_>>(), want);
    assert!(audio.iter().all(|(n, d)| *d == voice_data(*n)));
    assert_eq!(decode_packets(&pk).unwrap().1.len(), 30, "the audio does not disturb the face");
    // The patch vector: three patches (two in slot 0), and the same face as
    // without them (old decoders skip nothing they need).
    let pk = read("patches_short");
    let slots: Vec<u8> = pk
        .iter()
        .filter_map(|p| match p {
            Packet::Patch(p) => Some(p.slot),
            _ => None,
        })
        .collect();
    assert_eq!(slots, vec![0, 1, 0]);
    let plain: Vec<Packet> = pk.iter().filter(|p| !matches!(p, Packet::Patch(_))).cloned().collect();
    assert_eq!(decode_packets(&pk).unwrap().1, decode_packets(&plain).unwrap().1);
    // The envelope costs at most 2 bytes per frame packet in every vector but the I packets.
    for name in NAMES {
        for p in read(name) {
            if let Packet::Frame(f) = &p
                && let Start::After(s) = f.start
                && s < 15
            {
                assert_eq!(p.encode().len(), f.payload.len() + 2);
            }
        }
    }
}
